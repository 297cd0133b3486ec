"""The mock vehicle's command handling (:class:`CommandsMixin`): COMMAND_LONG / COMMAND_INT, one
handler per supported command, each answered by one COMMAND_ACK. It sits on the safety room
(:class:`~skymason.mock_autopilot.safety.SafetyMixin`), whose refusals it applies: a mode that
needs a position estimate while there is none, a goto outside an enforced geofence, arming
with the fence breached, the gripper disabled by its parameter."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from skymason.vehicles.geo import global_to_ned
from skymason.mock_autopilot.mission_protocol import GLOBAL_FRAMES, RELATIVE_ALT_FRAMES
from skymason.mock_autopilot.modes import Behavior, FlightMode
from skymason.mock_autopilot.safety import SafetyMixin

from skymason.mock_autopilot.vehicle_config import M, FORCE_DISARM_MAGIC, _INT32_MAX

__all__ = ['CommandsMixin', 'CommandHandler', 'Params']

Params = tuple[float, ...]
"""A command's seven parameters (COMMAND_INT's x/y are integers, still numbers)."""
CommandHandler = Callable[[Params, int, bool, float, list[Callable[[], None]]], int]
"""``handler(params, frame, is_int, now_s, after) -> MAV_RESULT``; ``after`` collects what to do
once the ACK is sent (e.g. a GRASP report)."""


class CommandsMixin(SafetyMixin):
    """The command handlers (``_cmd_*``) and their dispatch table."""

    _homemsg: Any  # HOME_POSITION as the telemetry room sends it (its x, y, z: home in the local frame)

    def _switch(self, mode: FlightMode) -> int:
        """Switch to ``mode`` unless the safety room refuses it now (no position estimate)."""
        refused = self._mode_refusal(mode)
        return refused if refused is not None else self._set_mode(mode)

    def _cmd_arm(self, p: Params, frame: int, is_int: bool, now_s: float, after: list[Callable[[], None]]) -> int:
        if p[0] >= 0.5:
            if self.armed:
                return M.MAV_RESULT_ACCEPTED
            refused = self._arm_refusal()
            if refused is not None:
                return refused
            result = self._arm()
            if result == M.MAV_RESULT_ACCEPTED:
                self._on_armed()
            return result
        return self._disarm(force=int(p[1]) == FORCE_DISARM_MAGIC)

    def _cmd_takeoff(self, p: Params, frame: int, is_int: bool, now_s: float, after: list[Callable[[], None]]) -> int:
        if not self.armed:
            if self.px4:
                self._statustext(M.MAV_SEVERITY_CRITICAL, "Takeoff denied: disarmed")
                return M.MAV_RESULT_DENIED
            return M.MAV_RESULT_FAILED  # ArduCopter: Mode::do_user_takeoff refuses a disarmed vehicle, silently
        refused = self._mode_refusal(self.modes.takeoff if self.px4 else self.mode)
        if refused is not None:
            return refused
        k = self.kin
        alt = p[6]
        if self.px4:
            height = (alt - self.home.alt_m) if (math.isfinite(alt) and alt != 0) else self.takeoff_alt_m
        else:
            if self.mode.behavior is not Behavior.SETPOINT:
                self._statustext(M.MAV_SEVERITY_CRITICAL, "Takeoff requires GUIDED mode")
                return M.MAV_RESULT_FAILED
            if not k.on_ground:  # Mode::do_user_takeoff: "can't takeoff again!" (not land_complete)
                return M.MAV_RESULT_FAILED
            height = alt if (math.isfinite(alt) and alt > 0) else self.takeoff_alt_m
        if self.config.takeoff_to_param:
            height = self.takeoff_alt_m
        height = max(0.5, height)
        if self.px4:
            self._set_mode(self.modes.takeoff)
        # PX4's param7 is AMSL (converted to the local frame above); ArduPilot's is metres above
        # *home* (ArduCopter mode_guided.cpp do_user_takeoff_start: ABOVE_HOME), so from where
        # HOME_POSITION is in the local frame
        down = -height if self.px4 else float(self._homemsg.z) - height
        yaw = math.radians(p[3]) if math.isfinite(p[3]) else None
        k.set_target(k.north, k.east, down, yaw)
        self._taking_off = True
        return M.MAV_RESULT_ACCEPTED

    def _cmd_land(self, p: Params, frame: int, is_int: bool, now_s: float, after: list[Callable[[], None]]) -> int:
        return self._switch(self.modes.land)

    def _cmd_rtl(self, p: Params, frame: int, is_int: bool, now_s: float, after: list[Callable[[], None]]) -> int:
        if not self.armed and self.px4:  # (ArduCopter switches to RTL disarmed, as DO_SET_MODE RTL does)
            return M.MAV_RESULT_DENIED
        return self._switch(self.modes.rtl)

    def _cmd_set_mode(self, p: Params, frame: int, is_int: bool, now_s: float, after: list[Callable[[], None]]) -> int:
        if not (int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
            return M.MAV_RESULT_UNSUPPORTED
        mode = self.modes.from_command(p[1], p[2])
        if mode is None:
            return M.MAV_RESULT_DENIED
        if self.config.modes_need_arming and not self.armed and mode is not self.mode:
            self._statustext(M.MAV_SEVERITY_CRITICAL, f"Mode {mode.name} denied: disarmed")
            return M.MAV_RESULT_DENIED
        return self._switch(mode)

    def _cmd_reposition(self, p: Params, frame: int, is_int: bool, now_s: float, after: list[Callable[[], None]]) -> int:
        if not self.armed:
            return M.MAV_RESULT_DENIED
        if is_int and frame not in GLOBAL_FRAMES and frame not in RELATIVE_ALT_FRAMES:
            return M.MAV_RESULT_UNSUPPORTED
        n, e, d = self._global_point(p, frame, is_int)
        if not (math.isfinite(n) and math.isfinite(e) and math.isfinite(d)):
            return M.MAV_RESULT_DENIED
        refused = self._mode_refusal(self.modes.reposition)
        if refused is None:
            refused = self._fence_refusal(n, e, d)
        if refused is not None:
            return refused
        self._set_mode(self.modes.reposition)
        self.kin.speed_override_m_s = min(p[0], self.max_speed_m_s) if (math.isfinite(p[0]) and p[0] > 0) else None
        self.kin.set_target(n, e, d, p[3] if math.isfinite(p[3]) else None)
        self._taking_off = False
        return M.MAV_RESULT_ACCEPTED

    def _cmd_mission_start(self, p: Params, frame: int, is_int: bool, now_s: float, after: list[Callable[[], None]]) -> int:
        items = self.mission.items
        if not items:
            return M.MAV_RESULT_DENIED
        refused = self._mode_refusal(self.modes.mission)
        if refused is not None:
            return refused
        first = p[0]
        if math.isfinite(first) and 0 <= first < len(items):
            self.mission_current = int(first)
        elif self.mission_state == M.MISSION_STATE_COMPLETE:
            self.mission_current = 0
        self.mission_state = M.MISSION_STATE_ACTIVE
        self._item_phase = None
        return self._set_mode(self.modes.mission)

    def _cmd_set_current(self, p: Params, frame: int, is_int: bool, now_s: float, after: list[Callable[[], None]]) -> int:
        return M.MAV_RESULT_ACCEPTED if self._set_mission_current(int(p[0])) else M.MAV_RESULT_DENIED

    def _cmd_pause_continue(self, p: Params, frame: int, is_int: bool, now_s: float, after: list[Callable[[], None]]) -> int:
        if int(p[0]) == 0:
            return self._switch(self.modes.hold)
        return self._switch(self.modes.mission)

    def _cmd_change_speed(self, p: Params, frame: int, is_int: bool, now_s: float, after: list[Callable[[], None]]) -> int:
        return M.MAV_RESULT_ACCEPTED if self._change_speed(p[0], p[1]) else M.MAV_RESULT_DENIED

    def _cmd_gripper(self, p: Params, frame: int, is_int: bool, now_s: float, after: list[Callable[[], None]]) -> int:
        if not self._gripper_enabled():  # PD_GRIPPER_EN / GRIP_ENABLE = 0: no gripper configured
            self._statustext(M.MAV_SEVERITY_WARNING, "Gripper disabled: PD_GRIPPER_EN = 0" if self.px4
                             else "Gripper disabled: GRIP_ENABLE = 0")
            return M.MAV_RESULT_UNSUPPORTED if self.px4 else M.MAV_RESULT_FAILED
        self._gripper_commands += 1
        lie = self._gripper_commands == self.config.grasp_sensor_lies_at
        after.append(self._build_lying_grasp if lie else self._build_grasp)  # the sensor reports right after the ACK
        r = self._gripper(p[1], now_s)
        reports = self.params.semantic("grasp_ack")  # SKM_GRASP_ACK: 1 the outcome, 0 the actuator only
        return r if reports is None or reports >= 0.5 else M.MAV_RESULT_ACCEPTED

    def _cmd_request_message(self, p: Params, frame: int, is_int: bool, now_s: float, after: list[Callable[[], None]]) -> int:
        build = self._builders.get(int(p[0]))
        if build is None:  # ArduPilot: GCS_MAVLINK::handle_command_request_message, try_send_message_by_id fails
            return M.MAV_RESULT_UNSUPPORTED if self.px4 else M.MAV_RESULT_FAILED
        after.append(build)
        return M.MAV_RESULT_ACCEPTED

    def _cmd_capabilities(self, p: Params, frame: int, is_int: bool, now_s: float, after: list[Callable[[], None]]) -> int:
        after.append(self._build_autopilot_version)
        return M.MAV_RESULT_ACCEPTED

    def _cmd_home(self, p: Params, frame: int, is_int: bool, now_s: float, after: list[Callable[[], None]]) -> int:
        after.append(self._build_home)
        return M.MAV_RESULT_ACCEPTED

    def _cmd_set_home(self, p: Params, frame: int, is_int: bool, now_s: float, after: list[Callable[[], None]]) -> int:
        self._statustext(M.MAV_SEVERITY_WARNING, "Home is fixed at the site origin")
        return M.MAV_RESULT_DENIED

    def _cmd_message_interval(self, p: Params, frame: int, is_int: bool, now_s: float, after: list[Callable[[], None]]) -> int:
        if not (math.isfinite(p[0]) and math.isfinite(p[1])):
            return M.MAV_RESULT_DENIED
        msg_id, interval_us = int(p[0]), p[1]
        rate = None if interval_us == 0 else (0.0 if interval_us < 0 else 1e6 / interval_us)
        if self.set_message_rate(msg_id, rate):
            return M.MAV_RESULT_ACCEPTED
        if self.px4:
            return M.MAV_RESULT_UNSUPPORTED
        self._statustext(M.MAV_SEVERITY_INFO, f"No ap_message for mavlink id ({msg_id})")  # (as ArduCopter 4.7)
        return M.MAV_RESULT_DENIED

    def _cmd_inject_failure(self, p: Params, frame: int, is_int: bool, now_s: float, after: list[Callable[[], None]]) -> int:
        # signed (signing on), or opted in and from a configured link address (signing off)
        if not (self._src_signed or (self.config.allow_fault_injection and self._src_trusted)):
            self.refused["INJECT_FAILURE"] += 1
            self._statustext(M.MAV_SEVERITY_WARNING, "Failure injection denied: unauthorised source")
            return M.MAV_RESULT_DENIED
        if not self.params.semantic("failure_injection_enabled") and "SYS_FAILURE_EN" in self.params:
            return M.MAV_RESULT_DENIED
        # (a MAVLINK_SIGNAL or MOTOR failure takes effect once the ACK is out: _pending)
        return self.inject_failure(int(p[0]), int(p[1]), now_s)

    def _command(self, cmd: int, p: Params, frame: int, is_int: bool, src: tuple[int, int], now_s: float) -> int:
        """Execute one command and send its ACK; returns the MAV_RESULT.

        A command with an infinite parameter (no MAVLink command means anything by one), or
        whose parameters its handler cannot use (NaN where a number is needed...), is DENIED."""
        after: list[Callable[[], None]] = []
        handler = self._commands.get(cmd)
        if handler is None:
            result = M.MAV_RESULT_UNSUPPORTED
        elif any(isinstance(v, float) and math.isinf(v) for v in p):
            result = M.MAV_RESULT_DENIED
        else:
            try:
                result = handler(p, frame, is_int, now_s, after)
            except (ValueError, OverflowError, TypeError, IndexError):
                self.errors["handler"] += 1
                result, after = M.MAV_RESULT_DENIED, []
        self._ack(cmd, result, src)
        for fn in after:
            fn()
        return result

    def _ack(self, command: int, result: int, src: tuple[int, int]) -> None:
        self._emit(self._mav.command_ack_encode(command, result, 0, 0, src[0], src[1]))

    def _global_point(self, p: Params, frame: int, is_int: bool) -> tuple[float, float, float]:
        """Local NED of a command's position (x/y/z = lat/lon/alt); missing values keep the current ones."""
        k = self.kin
        n, e, d = k.north, k.east, k.down
        if is_int:
            have_xy = p[4] != _INT32_MAX and p[5] != _INT32_MAX and not (p[4] == 0 and p[5] == 0)
            lat, lon = p[4] / 1e7, p[5] / 1e7
        else:
            have_xy = math.isfinite(p[4]) and math.isfinite(p[5]) and not (p[4] == 0 and p[5] == 0)
            lat, lon = p[4], p[5]
        if have_xy:
            n, e, _ = global_to_ned(self.home, lat, lon, self.home.alt_m)
        z = p[6]
        if math.isfinite(z):
            d = -z if frame in RELATIVE_ALT_FRAMES else self.home.alt_m - z
        return n, e, d

    def _set_mission_current(self, seq: int) -> bool:
        if not 0 <= seq < len(self.mission.items):
            return False
        self.mission_current = seq
        self._item_phase = None
        self._item_hold_until = math.inf
        if self.mission_state == M.MISSION_STATE_COMPLETE:
            self.mission_state = M.MISSION_STATE_ACTIVE if self.mode.behavior is Behavior.MISSION else M.MISSION_STATE_PAUSED
        self._build_mission_current()
        return True

    def _init_commands(self) -> None:
        """The COMMAND_LONG / COMMAND_INT handlers, by command id (and SKM_GRASP_ACK set from
        the configured gripper ACK contract)."""
        if "SKM_GRASP_ACK" in self.params:
            self.params.set("SKM_GRASP_ACK", 1.0 if self.config.gripper_ack == "outcome" else 0.0)
        self._commands = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm,
            M.MAV_CMD_NAV_TAKEOFF: self._cmd_takeoff,
            M.MAV_CMD_NAV_LAND: self._cmd_land,
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH: self._cmd_rtl,
            M.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            M.MAV_CMD_DO_REPOSITION: self._cmd_reposition,
            M.MAV_CMD_MISSION_START: self._cmd_mission_start,
            M.MAV_CMD_DO_SET_MISSION_CURRENT: self._cmd_set_current,
            M.MAV_CMD_DO_PAUSE_CONTINUE: self._cmd_pause_continue,
            M.MAV_CMD_DO_CHANGE_SPEED: self._cmd_change_speed,
            M.MAV_CMD_DO_GRIPPER: self._cmd_gripper,
            M.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_capabilities,
            M.MAV_CMD_GET_HOME_POSITION: self._cmd_home,
            M.MAV_CMD_DO_SET_HOME: self._cmd_set_home,
            M.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_message_interval,
            M.MAV_CMD_INJECT_FAILURE: self._cmd_inject_failure,
        }

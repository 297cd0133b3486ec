"""The mock vehicle's flight (:class:`FlightMixin`): kinematics steps, flight modes and their
behaviours, arming, RTL and landing, position setpoints, speed changes and the gripper."""

from __future__ import annotations

import math
from typing import Any

from skymason.vehicles.geo import global_to_ned
from skymason.mock_autopilot.gripper import GripperOutcome
from skymason.mock_autopilot.mission_protocol import GLOBAL_FRAMES, RELATIVE_ALT_FRAMES
from skymason.mock_autopilot.modes import Behavior, FlightMode
from skymason.mock_autopilot.physics import ON_GROUND_TOLERANCE_M

from skymason.mock_autopilot.vehicle_config import M
from skymason.mock_autopilot.vehicle_state import VehicleState

__all__ = ['FlightMixin']


class FlightMixin(VehicleState):
    """How the vehicle moves and what its mode makes it do, in sim time."""

    # -------------------------------------------------------------- time & physics --
    def _advance(self, now_s: float) -> None:
        dt = now_s - self._t
        if dt <= 0 or self.crashed:
            if self.crashed:
                self._t = max(self._t, now_s)
            return
        # scheduled faults
        if now_s >= self._crash_at:
            self._crash_at = math.inf
            self._step(max(0.0, dt))
            self._t = now_s
            self.crash(now_s)
            return
        while self._outages and self._outages[0][0] <= now_s:
            start, end = self._outages.pop(0)
            self._silent_until = max(self._silent_until, end)
        remaining = dt
        for _ in range(16):
            step = remaining
            if self.armed and not self.kin.at_target():
                step = min(step, max(self.kin.time_to_target(), 1e-6))
            self._step(step)
            self._t += step
            remaining -= step
            self._logic(self._t)
            if remaining <= 1e-9:
                break
        self._step(max(0.0, remaining))
        self._t = now_s
        self._logic(now_s)

    def _step(self, dt: float) -> None:
        if dt <= 0:
            return
        self.kin.step(dt, self.armed)
        if self.armed:
            self._flight_time_s += dt

    def _logic(self, now_s: float) -> None:
        if now_s >= self._disarm_at:
            self._disarm_at = math.inf
            self._disarm(auto=True)
        if not self.armed:
            return
        b = self.mode.behavior
        k = self.kin
        if self._taking_off and k.at_target(0.01):
            self._taking_off = False
            if b is Behavior.TAKEOFF:
                self._statustext(M.MAV_SEVERITY_INFO, "Takeoff complete")
                self._set_mode(self.modes.hold)
        if b is Behavior.MISSION:
            self._mission_logic(now_s)
        elif b is Behavior.LAND:
            self._touchdown_check(now_s)
        elif b is Behavior.RTL:
            self._rtl_logic(now_s)

    def _touchdown_check(self, now_s: float) -> bool:
        k = self.kin
        if k.on_ground and k.td >= -ON_GROUND_TOLERANCE_M:
            if math.isinf(self._disarm_at):
                self._disarm_at = now_s + self.disarm_delay_s
            return True
        return False

    def _rtl_logic(self, now_s: float) -> bool:
        """Advance the RTL sequence (climb, transit over the spawn point, land); True when landed."""
        k = self.kin
        if self._rtl_phase is None:
            self._rtl_phase = "climb"
            k.set_target(k.north, k.east, min(k.down, -self.rtl_alt_m))
        if self._rtl_phase == "climb" and k.at_target(0.01):
            self._rtl_phase = "transit"
            k.set_target(self.spawn.north_m, self.spawn.east_m, k.down)
        if self._rtl_phase == "transit" and k.at_target(0.01):
            self._rtl_phase = "descend"
            k.set_target(self.spawn.north_m, self.spawn.east_m, 0.0)
        if self._rtl_phase == "descend":
            return self._touchdown_check(now_s)
        return False

    # ------------------------------------------------------------------- modes ------
    def _set_mode(self, mode: FlightMode) -> int:
        """Switch to ``mode``; returns a MAV_RESULT."""
        b = mode.behavior
        if b is Behavior.MISSION and not self.mission.items:
            self._statustext(M.MAV_SEVERITY_WARNING, "Mission mode denied: no mission")
            return M.MAV_RESULT_DENIED
        prev = self.mode
        self.mode = mode
        k = self.kin
        self._rtl_phase = None
        if b is not Behavior.LAND and b is not Behavior.RTL:
            self._disarm_at = math.inf if self.armed else self._disarm_at
        if prev.behavior is Behavior.MISSION and b is not Behavior.MISSION and self.mission_state == M.MISSION_STATE_ACTIVE:
            self.mission_state = M.MISSION_STATE_PAUSED
            self._item_phase = None
            self._item_hold_until = math.inf
        if b is Behavior.HOLD:
            if self.armed:
                k.hold()
            self._taking_off = False
        elif b is Behavior.SETPOINT:
            if self.px4 and self._setpoint is not None and self.armed:
                n, e, d, yaw = self._setpoint
                k.set_target(n, e, d, yaw)
            elif self.armed and prev is not mode:
                k.hold()
        elif b is Behavior.LAND:
            self._taking_off = False
            if self.armed:
                k.set_target(k.north, k.east, 0.0)
        elif b is Behavior.RTL:
            self._taking_off = False
            if self.armed:
                self._rtl_logic(self._t)
        elif b is Behavior.MISSION:
            if self.mission_state in (M.MISSION_STATE_COMPLETE,) or self.mission_current >= len(self.mission.items):
                self.mission_current = 0
            self.mission_state = M.MISSION_STATE_ACTIVE
            self._item_phase = None
            self._build_mission_current()
            if self.armed:
                self._mission_logic(self._t)
        if prev is not mode:
            self._statustext(M.MAV_SEVERITY_INFO, f"Mode {mode.name}")
        return M.MAV_RESULT_ACCEPTED

    def _prearm_ok(self) -> bool:
        return self._t - self._t0 >= self.config.armable_after_s

    def _arm(self) -> int:
        if self.armed:
            return M.MAV_RESULT_ACCEPTED
        if not self._prearm_ok():
            self._statustext(M.MAV_SEVERITY_CRITICAL, "Preflight Fail: estimator not ready")
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        if self.mode.behavior in (Behavior.LAND, Behavior.RTL):
            self._statustext(M.MAV_SEVERITY_CRITICAL, f"Arming denied: mode {self.mode.name} is not armable")
            return M.MAV_RESULT_DENIED
        self.armed = True
        self._disarm_at = math.inf
        self.kin.hold()
        self._statustext(M.MAV_SEVERITY_INFO, "Armed")
        if self.mode.behavior is Behavior.MISSION:
            self._mission_logic(self._t)
        return M.MAV_RESULT_ACCEPTED

    def _disarm(self, *, auto: bool = False, force: bool = False) -> int:
        if not self.armed:
            return M.MAV_RESULT_ACCEPTED
        if not self.kin.on_ground and not force:
            self._statustext(M.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
            return M.MAV_RESULT_DENIED
        self.armed = False
        self._taking_off = False
        self._disarm_at = math.inf
        if not self.kin.on_ground:  # forced disarm in the air: it falls
            self.kin.down = 0.0
            self.gripper.lose_brick()
        self.kin.hold()
        self._statustext(M.MAV_SEVERITY_INFO, "Disarmed (landed)" if auto else "Disarmed")
        if auto and self.px4 and self.mode.behavior in (Behavior.LAND, Behavior.RTL):
            self._set_mode(self.modes.hold)
        return M.MAV_RESULT_ACCEPTED

    # --------------------------------------------------------------- setpoints ------
    def _apply_setpoint(self, n: float, e: float, d: float, yaw: float | None) -> None:
        self._setpoint = (n, e, d, yaw)
        if self.mode.behavior is Behavior.SETPOINT and self.armed:
            self.kin.speed_override_m_s = None
            self.kin.set_target(n, e, d, yaw)
            self._taking_off = False

    def _setpoint_local(self, msg: Any) -> None:
        mask = msg.type_mask
        if mask & 0b111 == 0b111:
            return  # velocity/acceleration-only setpoints are not supported
        k = self.kin
        f = msg.coordinate_frame
        x = msg.x if not mask & 1 else 0.0
        y = msg.y if not mask & 2 else 0.0
        z = msg.z if not mask & 4 else 0.0
        yaw = None if mask & 1024 else msg.yaw
        if f == M.MAV_FRAME_LOCAL_NED:
            n = k.north if mask & 1 else x
            e = k.east if mask & 2 else y
            d = k.down if mask & 4 else z
        elif f in (M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED):
            n, e, d = k.north + x, k.east + y, k.down + z
        elif f in (M.MAV_FRAME_BODY_OFFSET_NED, M.MAV_FRAME_BODY_FRD):
            c, s = math.cos(k.yaw), math.sin(k.yaw)
            n, e, d = k.north + c * x - s * y, k.east + s * x + c * y, k.down + z
        else:
            return
        self._apply_setpoint(n, e, d, yaw)

    def _setpoint_global(self, msg: Any) -> None:
        mask = msg.type_mask
        if mask & 0b111 == 0b111:
            return
        f = msg.coordinate_frame
        if f not in GLOBAL_FRAMES and f not in RELATIVE_ALT_FRAMES:
            return
        k = self.kin
        n, e, _ = global_to_ned(self.home, msg.lat_int / 1e7, msg.lon_int / 1e7, self.home.alt_m)
        if mask & 1 or mask & 2:
            n, e = k.north, k.east
        d = k.down if mask & 4 else (-msg.alt if f in RELATIVE_ALT_FRAMES else self.home.alt_m - msg.alt)
        self._apply_setpoint(n, e, d, None if mask & 1024 else msg.yaw)

    def _change_speed(self, kind: float, speed: float) -> bool:
        """DO_CHANGE_SPEED: speeds clamped to the vehicle's limits; False if refused (NaN, inf)."""
        if not (math.isfinite(speed) and math.isfinite(kind)):
            return False
        if speed <= 0:
            if speed == -2:
                self.kin.speed_override_m_s = None
            return True
        if int(kind) == 2:
            self.kin.climb_rate_m_s = min(speed, self.max_vertical_m_s)
        elif int(kind) == 3:
            self.kin.descent_rate_m_s = min(speed, self.max_vertical_m_s)
        else:
            self.kin.speed_override_m_s = min(speed, self.max_speed_m_s)
        return True

    def _gripper(self, action: float, now_s: float) -> int:
        k = self.kin
        res = self.gripper.command(action, k.north, k.east, k.down + self.config.gripper_offset_m, now_s)
        oc = res.outcome
        sev = M.MAV_SEVERITY_INFO if oc.mav_result == M.MAV_RESULT_ACCEPTED else M.MAV_SEVERITY_WARNING
        where = f" (brick {res.brick_id})" if res.brick_id is not None else ""
        self._statustext(sev, f"Gripper: {oc.text}{where}")
        if oc is GripperOutcome.PLACED or oc is GripperOutcome.DROPPED_ON_FILLED:
            self._build_site_state()
        return oc.mav_result

    # ================================================================ internals ====
    def _apply_params(self) -> None:
        p = self.params
        k = self.kin
        c = self.config

        def get(key: str, default: float, lo: float, hi: float) -> float:  # clamped to the vehicle's limits
            v = p.semantic(key)
            v = v if (v is not None and math.isfinite(v) and v) else default
            return max(lo, min(hi, v))

        k.horizontal_speed_m_s = get("horizontal_speed_m_s", c.horizontal_speed_m_s, 0.05, self.max_speed_m_s)
        k.climb_rate_m_s = get("climb_rate_m_s", c.climb_rate_m_s, 0.05, self.max_vertical_m_s)
        k.descent_rate_m_s = get("descent_rate_m_s", c.descent_rate_m_s, 0.05, self.max_vertical_m_s)
        self.takeoff_alt_m = get("takeoff_alt_m", c.takeoff_alt_m, 0.5, c.max_altitude_m)
        self.rtl_alt_m = get("rtl_alt_m", 5.0, 1.0, c.max_altitude_m)
        self.acceptance_radius_m = get("acceptance_radius_m", 0.3, 0.05, 1000.0)
        self.disarm_delay_s = get("disarm_delay_s", 0.0, 0.0, 3600.0)

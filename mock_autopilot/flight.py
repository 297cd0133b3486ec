"""The mock vehicle's flight (:class:`FlightMixin`): kinematics steps, flight modes and their
behaviours, arming, RTL and landing, setpoints and stick input, speed changes and the gripper.

Setpoints (SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT, SET_ATTITUDE_TARGET) and MANUAL_CONTROL
become a :class:`~skymason.mock_autopilot.physics.Motion`: per axis group a position or a
velocity, and a heading or a yaw rate, flown by the kinematics. A velocity-type command (a
velocity, acceleration, attitude, yaw rate or stick input) lasts ``setpoint_timeout_s`` /
``manual_timeout_s`` sim seconds unless renewed, then the vehicle holds. What is not flown is
said in a STATUSTEXT (at most once per sim second per reason); see the package README."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from skymason.vehicles.geo import global_to_ned
from skymason.mock_autopilot.gripper import GripperOutcome
from skymason.mock_autopilot.mission_protocol import GLOBAL_FRAMES, RELATIVE_ALT_FRAMES
from skymason.mock_autopilot.modes import Behavior, FlightMode
from skymason.mock_autopilot.physics import ON_GROUND_TOLERANCE_M, TILT_PER_M_S, Motion

from skymason.mock_autopilot.vehicle_config import GRIP_GRAB_PWM, GRIP_RELEASE_PWM, M
from skymason.mock_autopilot.vehicle_state import VehicleState

__all__ = ['FlightMixin', 'STICK_MODES', 'MANUAL_YAW_RATE_RAD_S', 'STICK_DEADZONE']

GRIP_ACTUATION_S = 0.5
"""ArduPilot's servo gripper: the move is over (``Gripper load grabbed``) 0.5 s after the command."""
LAND_ALT_LOW_M = 10.0
"""ArduCopter's LAND_ALT_LOW default (1000 cm): below it a landing comes down at LAND_SPEED."""

STICK_MODES = frozenset({"POSCTL", "ALTCTL", "LOITER", "ALT_HOLD", "POSHOLD"})
"""Modes that fly MANUAL_CONTROL sticks (PX4 Position / Altitude, ArduCopter LOITER / ALT_HOLD /
POSHOLD); the mock flies them alike (velocities, no drift)."""
_STICK_MODES = STICK_MODES
MANUAL_YAW_RATE_RAD_S = math.radians(150.0)
"""Yaw rate at full yaw stick (PX4 ``MPC_MAN_Y_MAX``), rad/s."""
STICK_DEADZONE = 0.05
"""Sticks within this fraction of full scale of centre count as centred."""
_AXIS_UNUSED = 32767  # MANUAL_CONTROL: INT16_MAX marks an axis as not used
_THRUST_BODY_SET = 32  # ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET (not in this pymavlink dialect)
_LOCAL_FRAMES = frozenset({M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED,
                           M.MAV_FRAME_BODY_OFFSET_NED, M.MAV_FRAME_BODY_FRD})
_BODY_FRAMES = frozenset({M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED, M.MAV_FRAME_BODY_FRD})
"""Frames whose velocities and accelerations are along the vehicle's heading (rotated by its yaw
when the setpoint arrives, as PX4 and ArduPilot do)."""
_POS_BITS = (M.POSITION_TARGET_TYPEMASK_X_IGNORE, M.POSITION_TARGET_TYPEMASK_Y_IGNORE, M.POSITION_TARGET_TYPEMASK_Z_IGNORE)
_VEL_BITS = (M.POSITION_TARGET_TYPEMASK_VX_IGNORE, M.POSITION_TARGET_TYPEMASK_VY_IGNORE, M.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
_ACC_BITS = (M.POSITION_TARGET_TYPEMASK_AX_IGNORE, M.POSITION_TARGET_TYPEMASK_AY_IGNORE, M.POSITION_TARGET_TYPEMASK_AZ_IGNORE)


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
            if self._control_until < self._t + step:  # a setpoint or stick timeout within the step
                step = max(self._control_until - self._t, 0.0)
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
        if not self.px4:
            self._landing_rate()
        self.kin.step(dt, self.armed)
        if self.armed:
            self._flight_time_s += dt

    def _logic(self, now_s: float) -> None:
        if self._grip_report is not None and now_s >= self._grip_report[0]:
            self._statustext(M.MAV_SEVERITY_INFO, self._grip_report[1])
            self._grip_report = None
        if now_s >= self._disarm_at:
            self._disarm_at = math.inf
            self._disarm(auto=True)
        if now_s >= self._control_until - 1e-9:
            self._control_timeout()
        self._safety_logic(now_s)  # geofence, injected failures and failsafes (safety.py, issue 13)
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
            k.set_target(*self._rtl_point(), k.down)  # home or the closest rally point (safety.py)
        if self._rtl_phase == "transit" and k.at_target(0.01):
            self._rtl_phase = "descend"
            k.set_target(*self._rtl_point(), 0.0)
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
        control_until, self._control_until = self._control_until, math.inf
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
            if self.px4 and self.armed and self._resume_setpoint():
                pass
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
        if self.kin.velocity_control and math.isinf(self._control_until):
            self._control_until = control_until  # (the same mode again: the velocity still times out)
        if prev is not mode:
            self._statustext(M.MAV_SEVERITY_INFO, f"Mode {mode.name}")
        return M.MAV_RESULT_ACCEPTED

    def _prearm_ok(self) -> bool:
        return self._t - self._t0 >= self.config.armable_after_s

    def _arm(self) -> int:
        if self.armed:
            return M.MAV_RESULT_ACCEPTED
        # ArduCopter refuses an arming with MAV_RESULT_FAILED and says why in an "Arm: ..."
        # STATUSTEXT (AP_Arming: "Arm" for a requested arming, "PreArm" for the periodic checks)
        if not self._prearm_ok():
            if self.px4:
                self._statustext(M.MAV_SEVERITY_CRITICAL, "Preflight Fail: estimator not ready")
                return M.MAV_RESULT_TEMPORARILY_REJECTED
            self._statustext(M.MAV_SEVERITY_CRITICAL, "Arm: Need Position Estimate")
            return M.MAV_RESULT_FAILED
        if self.mode.behavior in (Behavior.LAND, Behavior.RTL):
            if self.px4:
                self._statustext(M.MAV_SEVERITY_CRITICAL, f"Arming denied: mode {self.mode.name} is not armable")
                return M.MAV_RESULT_DENIED
            self._statustext(M.MAV_SEVERITY_CRITICAL, f"Arm: {self.mode.name} mode not armable")
            return M.MAV_RESULT_FAILED
        self.armed = True
        self._disarm_at = math.inf
        self.kin.hold()
        self._statustext(M.MAV_SEVERITY_INFO, "Armed" if self.px4 else "Arming motors")
        if self.px4 and self.mode.behavior is Behavior.SETPOINT:
            self._resume_setpoint()  # PX4 flies the Offboard setpoint streamed before arming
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
        if self.px4:
            self._statustext(M.MAV_SEVERITY_INFO, "Disarmed (landed)" if auto else "Disarmed")
        else:
            self._statustext(M.MAV_SEVERITY_INFO, "Disarming motors")
        if auto and self.px4 and self.mode.behavior in (Behavior.LAND, Behavior.RTL):
            self._set_mode(self.modes.hold)
        return M.MAV_RESULT_ACCEPTED

    # --------------------------------------------------------------- setpoints ------
    def _refuse(self, key: str, text: str) -> None:
        """Say why a setpoint or stick input is not flown: a STATUSTEXT, at most once per sim
        second for each reason ``key`` (clients stream at 10-50 Hz)."""
        last = self._refusal_t.get(key)
        if last is not None and 0.0 <= self._t - last < 1.0:
            return
        self._refusal_t[key] = self._t
        self._statustext(M.MAV_SEVERITY_WARNING, text)

    def _setpoint_flyable(self, what: str) -> bool:
        """True if setpoints are flown now (Offboard / GUIDED, armed); else say why."""
        if self.mode.behavior is not Behavior.SETPOINT:
            if self.px4:
                self._refuse("sp-mode", f"{what} held for OFFBOARD: mode {self.mode.name}")
            else:
                self._refuse("sp-mode", f"{what} ignored: mode {self.mode.name}, not GUIDED")
            return False
        if not self.armed:
            self._refuse("sp-disarmed", f"{what} held until armed" if self.px4 else f"{what} ignored: disarmed")
            return False
        return True

    def _apply_setpoint(self, n: float, e: float, d: float, yaw: float | None) -> None:
        self._setpoint = (n, e, d, yaw)
        self._sp_motion = None
        if self._setpoint_flyable("Setpoint"):
            self.kin.speed_override_m_s = None
            self.kin.set_target(n, e, d, yaw)
            self._taking_off = False
            self._control_until = math.inf

    def _fly_motion(self, m: Motion, what: str) -> None:
        """A setpoint converted to a :class:`Motion`: flown now, or kept for a switch to Offboard."""
        k = self.kin
        if m.is_position:
            n, e = m.ne if m.ne is not None else (k.north, k.east)
            self._apply_setpoint(n, e, m.down if m.down is not None else k.down, m.yaw)
            return
        self._sp_motion = (self._t, m)
        if self._setpoint_flyable(what):
            self._start_motion(m, self._t, "setpoint")

    def _start_motion(self, m: Motion, since: float, source: str) -> None:
        k = self.kin
        k.speed_override_m_s = None
        k.fly(m)
        self._taking_off = False
        timeout = self.setpoint_timeout_s if source == "setpoint" else self.manual_timeout_s
        self._control_until = since + timeout if k.velocity_control else math.inf
        self._control_source = source

    def _resume_setpoint(self) -> bool:
        """PX4 entering Offboard (or arming in it): fly the setpoint streamed before, if any
        (a velocity-type one only while it has not timed out); True if one is flown."""
        if self._sp_motion is not None:
            t, m = self._sp_motion
            if self._t - t < self.setpoint_timeout_s:
                self._start_motion(m, t, "setpoint")
                return True
            return False
        if self._setpoint is not None:
            n, e, d, yaw = self._setpoint
            self.kin.set_target(n, e, d, yaw)
            return True
        return False

    def _control_timeout(self) -> None:
        """No new velocity-type setpoint or stick input in time: hold (PX4 / ArduPilot stop too)."""
        self._control_until = math.inf
        if self.kin.velocity_control:
            self.kin.stop_velocity()
            if self._control_source == "manual":
                self._refuse("manual-timeout", "Manual control lost: holding position")
            else:
                self._refuse("sp-timeout", "Setpoint timeout: holding position")

    def _integration_dt(self, kind: str) -> float:
        """Sim seconds since the previous setpoint of ``kind`` (acceleration, attitude rates), 0
        for the first one of a stream (or after a timeout)."""
        prev = self._sp_integrate
        self._sp_integrate = (kind, self._t)
        if prev is None or prev[0] != kind:
            return 0.0
        dt = self._t - prev[1]
        return dt if 0.0 <= dt <= self.setpoint_timeout_s else 0.0

    def _fly_target(self, ne: tuple[float, float] | None, d: float | None, vel_ne: tuple[float, float] | None,
                    vel_d: float | None, acc_ne: tuple[float, float] | None, acc_d: float | None,
                    yaw: float | None, yaw_rate: float | None) -> None:
        """The fields of a SET_POSITION_TARGET_* that are used (NED, absolute positions), per axis
        group: a position wins (velocity and acceleration are then feed-forward, not flown), then a
        velocity, then an acceleration (integrated into the velocity setpoint by setpoint)."""
        if ne is None and d is None and vel_ne is None and vel_d is None and acc_ne is None and acc_d is None \
                and yaw is None and yaw_rate is None:
            self._refuse("sp-empty", "Setpoint refused: all fields ignored")
            return
        k = self.kin
        h_acc = ne is None and vel_ne is None and acc_ne is not None
        v_acc = d is None and vel_d is None and acc_d is not None
        if h_acc or v_acc:
            dt = self._integration_dt("acceleration")
            if h_acc and acc_ne is not None:
                vel_ne = (k.vn + acc_ne[0] * dt, k.ve + acc_ne[1] * dt)
            if v_acc and acc_d is not None:
                vel_d = k.vd + acc_d * dt
        self._fly_motion(Motion(ne=ne, vel_ne=None if ne is not None else vel_ne, down=d,
                                vel_d=None if d is not None else vel_d, yaw=yaw,
                                yaw_rate=None if yaw is not None else yaw_rate), "Setpoint")

    def _setpoint_refused(self, msg: Any, frame_ok: bool) -> bool:
        """Say why a SET_POSITION_TARGET_* cannot be flown (its frame, a force setpoint); True if so."""
        if not frame_ok:
            self._refuse("sp-frame", f"Setpoint refused: frame {msg.coordinate_frame} not supported")
            return True
        if msg.type_mask & M.POSITION_TARGET_TYPEMASK_FORCE_SET and _used(msg.type_mask, _ACC_BITS,
                                                                         (msg.afx, msg.afy, msg.afz)):
            self._refuse("sp-force", "Setpoint refused: force setpoints not supported")
            return True
        return False

    def _setpoint_local(self, msg: Any) -> None:
        f = msg.coordinate_frame
        if self._setpoint_refused(msg, f in _LOCAL_FRAMES):
            return
        mask = msg.type_mask
        k = self.kin
        body = f in _BODY_FRAMES
        c, s = math.cos(k.yaw), math.sin(k.yaw)

        def rot(x: float, y: float) -> tuple[float, float]:
            return (c * x - s * y, s * x + c * y) if body else (x, y)

        ux, uy, uz = _used(mask, _POS_BITS, (msg.x, msg.y, msg.z), each=True)
        x, y, z = (v if u else 0.0 for v, u in ((msg.x, ux), (msg.y, uy), (msg.z, uz)))
        ne: tuple[float, float] | None = None
        d: float | None = None
        if f == M.MAV_FRAME_LOCAL_NED:
            if ux or uy:
                ne = (x if ux else k.north, y if uy else k.east)
            d = z if uz else None
        else:  # offsets from where the vehicle is: NED (LOCAL_OFFSET_NED, BODY_NED) or rotated by its yaw
            if ux or uy:
                dn, de = (x, y) if f in (M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED) else rot(x, y)
                ne = (k.north + dn, k.east + de)
            d = k.down + z if uz else None
        vel_ne, vel_d = _group(mask, _VEL_BITS, (msg.vx, msg.vy, msg.vz), rot if body else None)
        acc_ne, acc_d = _group(mask, _ACC_BITS, (msg.afx, msg.afy, msg.afz), rot if body else None)
        yaw, yaw_rate = _yaw_fields(mask, msg.yaw, msg.yaw_rate)
        if yaw is not None and body:
            yaw += k.yaw  # relative to the heading in the body frames (as ArduPilot)
        self._fly_target(ne, d, vel_ne, vel_d, acc_ne, acc_d, yaw, yaw_rate)

    def _setpoint_global(self, msg: Any) -> None:
        f = msg.coordinate_frame
        if self._setpoint_refused(msg, f in GLOBAL_FRAMES or f in RELATIVE_ALT_FRAMES):
            return
        mask = msg.type_mask
        k = self.kin
        ux, uy, uz = _used(mask, _POS_BITS, (float(msg.lat_int), float(msg.lon_int), msg.alt), each=True)
        ne: tuple[float, float] | None = None
        if ux or uy:
            n, e, _ = global_to_ned(self.home, msg.lat_int / 1e7, msg.lon_int / 1e7, self.home.alt_m)
            ne = (n if ux else k.north, e if uy else k.east)
        d = (-msg.alt if f in RELATIVE_ALT_FRAMES else self.home.alt_m - msg.alt) if uz else None
        vel_ne, vel_d = _group(mask, _VEL_BITS, (msg.vx, msg.vy, msg.vz), None)
        acc_ne, acc_d = _group(mask, _ACC_BITS, (msg.afx, msg.afy, msg.afz), None)
        yaw, yaw_rate = _yaw_fields(mask, msg.yaw, msg.yaw_rate)
        self._fly_target(ne, d, vel_ne, vel_d, acc_ne, acc_d, yaw, yaw_rate)

    def _thrust_to_down_m_s(self, thrust: float) -> float:
        """Collective thrust 0..1 as a vertical speed: 0.5 hovers (PX4 ``MPC_THR_HOVER``), 1 climbs
        at the climb rate, 0 descends at the descent rate (m/s, down positive)."""
        k = self.kin
        th = min(max(thrust, 0.0), 1.0)
        return -(th - 0.5) * 2.0 * k.climb_rate_m_s if th >= 0.5 else (0.5 - th) * 2.0 * k.descent_rate_m_s

    def _attitude_target(self, msg: Any) -> None:
        """SET_ATTITUDE_TARGET as a kinematic target: the tilt asks for a horizontal velocity
        (:data:`TILT_PER_M_S`, the inverse of the reported attitude), the heading is flown at once,
        body rates: the yaw rate turns, roll and pitch rates change the tilt; thrust climbs or
        descends (0.5 = hover)."""
        mask = msg.type_mask
        if mask & _THRUST_BODY_SET:
            self._refuse("att-thrust-body", "Attitude refused: thrust_body not supported")
            return
        k = self.kin
        thrust_used = not mask & M.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE and math.isfinite(msg.thrust)
        vel_d = self._thrust_to_down_m_s(msg.thrust) if thrust_used else None
        yaw: float | None = None
        yaw_rate: float | None = None
        if not mask & M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
            q = [float(v) for v in msg.q]
            norm = math.sqrt(sum(v * v for v in q)) if all(math.isfinite(v) for v in q) else 0.0
            if not 0.5 < norm < 1.5:
                self._refuse("att-q", "Attitude refused: invalid quaternion")
                return
            w, x, y, z = (v / norm for v in q)
            roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
            pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
            yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
            heading = yaw
        else:
            rates = [(bit, v) for bit, v in ((M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE, msg.body_roll_rate),
                                             (M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE, msg.body_pitch_rate),
                                             (M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE, msg.body_yaw_rate))]
            used = [not mask & bit and math.isfinite(v) for bit, v in rates]
            if not any(used) and not thrust_used:
                self._refuse("att-empty", "Attitude refused: all fields ignored")
                return
            roll, pitch = k.attitude()  # the tilt now, changed by the roll and pitch rates
            dt = self._integration_dt("attitude rate")
            if used[0]:
                roll += rates[0][1] * dt
            if used[1]:
                pitch += rates[1][1] * dt
            yaw_rate = rates[2][1] if used[2] else None
            heading = k.yaw
        fwd, right = -pitch / TILT_PER_M_S, roll / TILT_PER_M_S
        c, s = math.cos(heading), math.sin(heading)
        self._fly_motion(Motion(vel_ne=(c * fwd - s * right, s * fwd + c * right), vel_d=vel_d, yaw=yaw,
                                yaw_rate=yaw_rate), "Attitude")

    def _manual_control(self, msg: Any) -> None:
        """MANUAL_CONTROL sticks (x forward, y right, r yaw: -1000..1000; z throttle 0..1000, 500
        = hover) in the position and altitude modes: velocities at the configured speeds."""
        sx, sy, sr = (_stick(v / 1000.0) if v != _AXIS_UNUSED else 0.0 for v in (msg.x, msg.y, msg.r))
        sz = _stick((min(max(msg.z, 0), 1000) - 500) / 500.0) if msg.z != _AXIS_UNUSED else 0.0
        k = self.kin
        moves = bool(sx or sy or sr or sz > 0.0 or (sz < 0.0 and not k.on_ground))
        if self.mode.name not in _STICK_MODES:
            if moves:
                self._refuse("manual-mode", f"Manual control ignored: mode {self.mode.name}")
            return
        if not self.armed:
            if moves:
                self._refuse("manual-disarmed", "Manual control ignored: disarmed")
            return
        if not moves:
            if k.velocity_control:
                k.stop_velocity()
            self._control_until = math.inf
            return
        h = k.horizontal_speed_m_s
        fwd, right = sx * h, sy * h
        mag = math.hypot(fwd, right)
        if mag > h:
            fwd, right = fwd * h / mag, right * h / mag
        c, s = math.cos(k.yaw), math.sin(k.yaw)
        vel_d = -sz * k.climb_rate_m_s if sz > 0.0 else -sz * k.descent_rate_m_s
        self._start_motion(Motion(vel_ne=(c * fwd - s * right, s * fwd + c * right), vel_d=vel_d,
                                  yaw_rate=sr * MANUAL_YAW_RATE_RAD_S if sr else None), self._t, "manual")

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
        if action in (0, 1):  # the servo moves whoever decides the brick (SERVO_OUTPUT_RAW)
            self.gripper_pwm = GRIP_GRAB_PWM if action == 1 else GRIP_RELEASE_PWM
        if not self.config.builtin_site:  # a plain autopilot: the servo moved, that is all it knows
            if action not in (0, 1):
                return M.MAV_RESULT_UNSUPPORTED
            self._statustext(M.MAV_SEVERITY_INFO, "Gripper load grabbing" if action == 1 else "Gripper load releasing")
            # ArduPilot's servo gripper reports the end of the move SERVO_ACTUATION_TIME (0.5 s) later,
            # unless another command came first (AP_Gripper_Servo::update)
            self._grip_report = None if self.px4 else (now_s + GRIP_ACTUATION_S, "Gripper load grabbed" if action == 1
                                                       else "Gripper load released")
            return M.MAV_RESULT_ACCEPTED
        res = self.gripper.command(action, k.north, k.east, k.down + self.config.gripper_offset_m, now_s)
        oc = res.outcome
        sev = M.MAV_SEVERITY_INFO if oc.mav_result == M.MAV_RESULT_ACCEPTED else M.MAV_SEVERITY_WARNING
        where = f" (brick {res.brick_id})" if res.brick_id is not None else ""
        self._statustext(sev, f"Gripper: {oc.text}{where}")
        if oc is GripperOutcome.PLACED or oc is GripperOutcome.DROPPED_ON_FILLED:
            self._build_site_state()
        return oc.mav_result

    def _landing_rate(self) -> None:
        """ArduCopter's landing (LAND, RTL's final descent) comes down at LAND_SPEED below
        LAND_ALT_LOW (10 m), at WPNAV_SPEED_DN above it (LAND_SPEED_HIGH 0: mode_land.cpp,
        land_run_vertical_control); every other descent at WPNAV_SPEED_DN."""
        k = self.kin
        landing = self.armed and (self.mode.behavior is Behavior.LAND
                                  or (self.mode.behavior is Behavior.RTL and self._rtl_phase == "descend"))
        k.descent_rate_m_s = self._land_speed_m_s if landing and -k.down < LAND_ALT_LOW_M else self._descent_m_s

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
        self._descent_m_s = k.descent_rate_m_s
        self._land_speed_m_s = get("land_speed_m_s", self._descent_m_s, 0.05, self.max_vertical_m_s)  # ArduPilot LAND_SPEED
        self.takeoff_alt_m = get("takeoff_alt_m", c.takeoff_alt_m, 0.5, c.max_altitude_m)
        self.rtl_alt_m = get("rtl_alt_m", 5.0, 1.0, c.max_altitude_m)
        self.acceptance_radius_m = get("acceptance_radius_m", 0.3, 0.05, 1000.0)
        self.disarm_delay_s = get("disarm_delay_s", 0.0, 0.0, 3600.0)


# ------------------------------------------------------------------ setpoint fields ----
def _used(mask: int, bits: tuple[int, int, int], values: tuple[float, float, float], *, each: bool = False) -> Any:
    """Which of three type_mask fields are used: the bit clear and the value finite (a NaN or
    infinite field counts as ignored, as a NaN position always did). ``each``: a tuple of three
    booleans; else True if any is used."""
    u = tuple(not mask & b and math.isfinite(v) for b, v in zip(bits, values))
    return u if each else any(u)


def _group(mask: int, bits: tuple[int, int, int], values: tuple[float, float, float],
           rot: Callable[[float, float], tuple[float, float]] | None) -> tuple[tuple[float, float] | None, float | None]:
    """A velocity or acceleration triple as (horizontal NED pair or None, down or None); an
    ignored horizontal component of a used pair is 0; ``rot`` turns body axes into NED."""
    ux, uy, uz = _used(mask, bits, values, each=True)
    ne: tuple[float, float] | None = None
    if ux or uy:
        x, y = (values[0] if ux else 0.0), (values[1] if uy else 0.0)
        ne = rot(x, y) if rot is not None else (x, y)
    return ne, (values[2] if uz else None)


def _yaw_fields(mask: int, yaw: float, yaw_rate: float) -> tuple[float | None, float | None]:
    y = yaw if not mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE and math.isfinite(yaw) else None
    r = yaw_rate if not mask & M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE and math.isfinite(yaw_rate) else None
    return y, r


def _stick(v: float) -> float:
    """A stick deflection (-1..1), 0 within the dead zone."""
    v = max(-1.0, min(1.0, v))
    return 0.0 if abs(v) < STICK_DEADZONE else v

"""The mock vehicle's telemetry (:class:`TelemetryMixin`): the messages it streams, built from its
state at their sim-time rates (capped in wall time), STATUSTEXT, and packing with field clamping."""

from __future__ import annotations

import math
import struct
from typing import Any

from skymason.planner.geometry import Ned
from skymason.vehicles.geo import ned_to_global
from skymason.mock_autopilot.modes import Behavior
from skymason.vehicles.site_protocol import SITE_STATE_PAYLOAD_TYPE, encode_site_state_from_flags, pad_payload

from skymason.mock_autopilot.vehicle_config import M, DEFAULT_STREAMS, GRASP_SENSOR_NAME, _SENSORS
from skymason.mock_autopilot.vehicle_state import VehicleState

__all__ = ['TelemetryMixin']


class _Stream:
    __slots__ = ("msg_id", "interval", "due", "build", "cap_interval")

    def __init__(self, msg_id: int, interval: float, cap_interval: float, due: float, build: Any):
        self.msg_id = msg_id
        self.cap_interval = cap_interval
        self.interval = max(interval, cap_interval)
        self.due = due
        self.build = build


class TelemetryMixin(VehicleState):
    """Streams and one-off messages; everything sent goes through :meth:`_emit`."""

    def _build_heartbeat(self) -> None:
        hb = self._hb
        b = self.mode.behavior
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if b is not Behavior.HOLD:
            base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if b in (Behavior.MISSION, Behavior.TAKEOFF, Behavior.LAND, Behavior.RTL):
            base |= M.MAV_MODE_FLAG_AUTO_ENABLED
        if self.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        hb.base_mode = base
        hb.custom_mode = self.mode.custom_mode
        hb.system_status = M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY
        if self._failsafe_active():  # both autopilots say CRITICAL while a failsafe holds the vehicle
            hb.system_status = M.MAV_STATE_CRITICAL
        self._emit(hb)

    def _build_sys_status(self) -> None:
        s = self._sys
        health = _SENSORS | M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
        s.onboard_control_sensors_health = self._sensor_health(health if self._prearm_ok() else health & ~M.MAV_SYS_STATUS_PREARM_CHECK)
        pct = self._reported_battery_pct()
        s.voltage_battery = int(14000 + 28 * pct)
        s.current_battery = 1500 if self.armed else 50
        s.battery_remaining = int(pct)
        self._emit(s)

    def _build_ext_sys_state(self) -> None:
        self._ess.landed_state = self.landed_state
        self._emit(self._ess)

    def _global_of(self, ned: tuple[float, float, float]) -> tuple[int, int, int]:
        g = ned_to_global(self.home, ned)
        return round(g.lat_deg * 1e7), round(g.lon_deg * 1e7), round(g.alt_m * 1000.0)

    def _build_gps(self) -> None:
        """GPS_RAW_INT: the receiver's fix (an injected GPS failure: none, or degraded and noisy)."""
        m = self._gps
        k = self.kin
        m.time_usec = int((self._t - self._t0) * 1e6)
        m.fix_type, m.satellites_visible, m.eph, m.epv, m.h_acc, m.v_acc = self._gps_fix()
        if m.fix_type == M.GPS_FIX_TYPE_NO_GPS:
            m.lat = m.lon = m.alt = 0
            m.vel = m.cog = 65535  # unknown
            self._emit(m)
            return
        dn, de = self._gps_noise() if self.failures else (0.0, 0.0)  # the receiver's own fix, not the estimate
        m.lat, m.lon, m.alt = self._global_of((k.north + dn, k.east + de, k.down))
        m.vel = int(math.hypot(k.vn, k.ve) * 100)
        m.cog = int(math.degrees(math.atan2(k.ve, k.vn)) % 360 * 100) if m.vel else 0
        self._emit(m)

    def _build_gpi(self) -> None:
        """GLOBAL_POSITION_INT: the autopilot's estimate (frozen horizontally without GPS)."""
        m = self._gpi
        k = self.kin
        m.time_boot_ms = self._time_boot_ms()
        frozen = self._frozen_ne is not None
        m.lat, m.lon, m.alt = self._global_of(self._estimate_ned()) if self.failures or frozen else self._global()
        m.relative_alt = int(round(-k.down * 1000.0))
        m.vx, m.vy, m.vz = (0, 0, int(k.vd * 100)) if frozen else (int(k.vn * 100), int(k.ve * 100), int(k.vd * 100))
        m.hdg = int(math.degrees(k.yaw) % 360.0 * 100) % 36000
        self._emit(m)

    def _build_lpn(self) -> None:
        """LOCAL_POSITION_NED: the estimate, as GLOBAL_POSITION_INT."""
        m = self._lpn
        k = self.kin
        m.time_boot_ms = self._time_boot_ms()
        if self.failures or self._frozen_ne is not None:
            n, e, d = self._estimate_ned()
            vn, ve = (0.0, 0.0) if self._frozen_ne is not None else (k.vn, k.ve)
            m.x, m.y, m.z, m.vx, m.vy, m.vz = n, e, d, vn, ve, k.vd
        else:
            m.x, m.y, m.z, m.vx, m.vy, m.vz = k.north, k.east, k.down, k.vn, k.ve, k.vd
        self._emit(m)

    def _build_attitude(self) -> None:
        m = self._att
        k = self.kin
        m.time_boot_ms = self._time_boot_ms()
        m.roll, m.pitch = k.attitude()
        m.yaw = k.yaw
        self._emit(m)

    def _build_vfr(self) -> None:
        m = self._vfr
        k = self.kin
        gs = math.hypot(k.vn, k.ve)
        m.airspeed = m.groundspeed = gs
        m.heading = int(math.degrees(k.yaw) % 360.0)
        m.throttle = 50 if self.armed else 0
        m.alt = self.home.alt_m - k.down
        m.climb = -k.vd
        self._emit(m)

    def _build_home(self) -> None:
        self._homemsg.time_usec = int((self._t - self._t0) * 1e6)
        self._emit(self._homemsg)

    def _build_origin(self) -> None:
        self._emit(self._origin)

    def _build_battery(self) -> None:
        """BATTERY_STATUS: what the battery reads (an injected failure reads low), its charge state
        by the flavour's thresholds (PX4 BAT_*_THR, ArduPilot BATT_LOW/CRT_*)."""
        m = self._bat
        pct = self._reported_battery_pct()
        cell = int(3500 + 7 * pct)
        m.voltages = [cell] * 4 + [65535] * 6
        m.current_battery = 1500 if self.armed else 50
        m.current_consumed = int(self._battery_capacity_mah() * (100.0 - pct) / 100.0)
        m.battery_remaining = int(pct)
        m.time_remaining = int(self.config.battery_endurance_s * pct / 100.0)
        m.charge_state = self._battery_charge_state()
        self._emit(m)

    def _build_mission_current(self) -> None:
        m = self._mcur
        n = len(self.mission.items)
        m.seq = min(self.mission_current, max(0, n - 1))
        m.total = n
        m.mission_state = self.mission_state
        m.mission_mode = 1 if self.mode.behavior is Behavior.MISSION else 0
        self._emit(m)

    def _build_autopilot_version(self) -> None:
        self._emit(self._apv)

    def _build_site_state(self) -> None:
        if not self.config.builtin_site:  # no built-in site: the TUNNEL site protocol is a site process's
            return
        site = self.site
        version, payloads = self._site_cache
        if version != site.version:
            payloads = [(len(p), pad_payload(p)) for p in encode_site_state_from_flags(site.placed_flags())]
            self._site_cache = (site.version, payloads)
        mav = self._mav
        for length, padded in payloads:
            self._emit(mav.tunnel_encode(0, 0, SITE_STATE_PAYLOAD_TYPE, length, padded))

    # ---------------------------------------------------------------- messages ------
    def _init_messages(self) -> None:
        c = self.config
        home = self.home
        self._home_lat = round(home.lat_deg * 1e7)
        self._home_lon = round(home.lon_deg * 1e7)
        self._hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4 if self.px4 else M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, M.MAV_STATE_STANDBY, 3)
        rc = _SENSORS | M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER  # (the RC receiver: RC_SIGNAL failures show here)
        self._sys = M.MAVLink_sys_status_message(rc, rc, rc, 200, 16800, 0, 100, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        self._ess = M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_MC, M.MAV_LANDED_STATE_ON_GROUND)
        self._gps = M.MAVLink_gps_raw_int_message(0, M.GPS_FIX_TYPE_3D_FIX, 0, 0, 0, 70, 110, 0, 0, 14, 0, 400, 600, 100, 0, 0)
        self._gpi = M.MAVLink_global_position_int_message(0, 0, 0, 0, 0, 0, 0, 0, 0)
        self._lpn = M.MAVLink_local_position_ned_message(0, 0, 0, 0, 0, 0, 0)
        self._att = M.MAVLink_attitude_message(0, 0, 0, 0, 0, 0, 0)
        self._vfr = M.MAVLink_vfr_hud_message(0, 0, 0, 0, 0, 0)
        if self.config.home_at_spawn:  # as a real vehicle: home is where it booted, not the site origin
            sp = self.spawn
            g = ned_to_global(home, sp)
            hlat, hlon, halt = round(g.lat_deg * 1e7), round(g.lon_deg * 1e7), round(g.alt_m * 1000)
            local = (float(sp.north_m), float(sp.east_m), float(sp.down_m))
        else:
            hlat, hlon, halt, local = self._home_lat, self._home_lon, round(home.alt_m * 1000), (0.0, 0.0, 0.0)
        self._homemsg = M.MAVLink_home_position_message(hlat, hlon, halt, *local, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0)
        self._origin = M.MAVLink_gps_global_origin_message(self._home_lat, self._home_lon, round(home.alt_m * 1000), 0)
        self._bat = M.MAVLink_battery_status_message(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767,
                                                     [4200, 4200, 4200, 4200] + [65535] * 6, 0, 0, -1, 100, 0,
                                                     M.MAV_BATTERY_CHARGE_STATE_OK, [0, 0, 0, 0], 0, 0)
        self._mcur = M.MAVLink_mission_current_message(0, 0, M.MISSION_STATE_NO_MISSION, 0)
        caps = (M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
                | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | (M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE if self.px4 else 0))  # ArduPilot sets no encoding bit
        version = (1 << 24 | 15 << 16 | 0 << 8 | 255) if self.px4 else (4 << 24 | 5 << 16 | 7 << 8 | 255)
        self._apv = M.MAVLink_autopilot_version_message(caps, version, version, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                                        0x4D4B, 0x0001, 0x4D4F434B0000 + c.system_id, [0] * 18)
        self._builders = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self._build_heartbeat,
            M.MAVLINK_MSG_ID_SYS_STATUS: self._build_sys_status,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._build_ext_sys_state,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self._build_gps,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._build_gpi,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._build_lpn,
            M.MAVLINK_MSG_ID_ATTITUDE: self._build_attitude,
            M.MAVLINK_MSG_ID_VFR_HUD: self._build_vfr,
            M.MAVLINK_MSG_ID_HOME_POSITION: self._build_home,
            M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: self._build_origin,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self._build_battery,
            M.MAVLINK_MSG_ID_MISSION_CURRENT: self._build_mission_current,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._build_autopilot_version,
            M.MAVLINK_MSG_ID_TUNNEL: self._build_site_state,
            M.MAVLINK_MSG_ID_NAMED_VALUE_INT: self._build_grasp,
            M.MAVLINK_MSG_ID_FENCE_STATUS: self._build_fence_status,
            M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self._build_servo_output,
        }

    def _init_streams(self, now_s: float) -> None:
        c = self.config
        overrides = dict(c.stream_rates_hz or {})
        self._streams: list[_Stream] = []
        for i, (msg_id, (rate, cap)) in enumerate(DEFAULT_STREAMS.items()):
            rate = overrides.get(msg_id, rate)
            cap_interval = c.speedup / min(cap, c.max_wall_rate_hz)
            interval = math.inf if rate <= 0 else 1.0 / rate
            s = _Stream(msg_id, interval, cap_interval, now_s, self._builders[msg_id])
            # stagger first emissions so that a fleet does not send in bursts
            if math.isfinite(s.interval):
                s.due = now_s + ((self.system_id * 0.137 + i * 0.071) % 1.0) * min(s.interval, 1.0) * 0.5
            else:
                s.due = math.inf
            self._streams.append(s)

    def _statustext(self, severity: int, text: str) -> None:
        self._emit(self._mav.statustext_encode(severity, text[:50].encode()))

    def set_message_rate(self, msg_id: int, rate_hz: float | None) -> bool:
        """Set the sim-time rate of stream ``msg_id`` (``None`` = default, 0 = off); False if not a stream."""
        if rate_hz is not None and not math.isfinite(rate_hz):
            return False
        for s in self._streams:
            if s.msg_id == msg_id:
                if rate_hz is None:
                    rate_hz = DEFAULT_STREAMS[msg_id][0]
                if rate_hz <= 0:
                    s.interval = s.due = math.inf
                else:
                    s.interval = max(1.0 / rate_hz, s.cap_interval)
                    s.due = min(s.due, self._t + s.interval)
                return True
        return False

    def _emit(self, msg: Any) -> None:
        mav = self._mav
        if self._signer is not None:
            self._signer.stamp(self._verifier._timestamp if self._verifier is not None else 0)
        try:
            buf = msg.pack(mav)
        except (struct.error, OverflowError, ValueError, TypeError):
            # a value out of its field's range (a runaway state): send it clamped, never raise
            self.errors["encode"] += 1
            try:
                _clamp_fields(msg)
                buf = msg.pack(mav)
            except Exception:
                return
        mav.seq = (mav.seq + 1) & 0xFF
        self._out.append(buf)

    def _flush(self, now_s: float) -> list[bytes]:
        self._report_changes()
        out = self._out
        self._out = []
        if self._loss:
            rnd = self._loss_rng.random
            out = [b for b in out if rnd() >= self._loss]
        if self._pending is not None:
            fault, self._pending = self._pending, None
            if fault == "crash":
                self.crash(now_s)
            elif fault == "link_off":
                self._link_off = True
        return out

    def _report_changes(self) -> None:
        state = (self.armed, self.mode.custom_mode, self.landed_state)
        if state != self._reported:
            self._reported = state
            self._build_heartbeat()
            self._build_ext_sys_state()

    def _report_airspace(self, now_s: float) -> None:
        """Tell the fleet's separation monitor where the vehicle went since the last tick
        (the vehicle body, not the gripper); on the ground or crashed it is out of the air."""
        air = self.airspace
        if air is None:  # (the caller asks only when the fleet watches)
            return
        k = self.kin
        if self.crashed or k.on_ground:
            if self._air_t is not None:
                air.remove(self.system_id, now_s)
                self._air_t = None
            return
        p = Ned(k.north, k.east, k.down)
        if self._air_t is None:
            air.place(self.system_id, now_s, p)
        else:
            air.move(self.system_id, self._air_t, p, now_s)
        self._air_t = now_s

    def _build_grasp(self, lie: bool = False) -> None:
        if not self.config.builtin_site:  # no built-in site: no grasp sensor either
            return
        held = self.gripper.holding != lie
        self._emit(M.MAVLink_named_value_int_message(self._time_boot_ms(), GRASP_SENSOR_NAME.encode(), int(held)))

    def _build_lying_grasp(self) -> None:
        self._build_grasp(lie=True)

    def _build_servo_output(self) -> None:
        """SERVO_OUTPUT_RAW (port 0, outputs 1-16): the gripper servo's PWM on its output, as
        ArduPilot's SERVOn_FUNCTION 28; the other outputs unused (0)."""
        pwm = [0] * 16
        pwm[self.config.gripper_servo_output - 1] = self.gripper_pwm
        self._emit(M.MAVLink_servo_output_raw_message(int((self._t - self._t0) * 1e6) & 0xFFFFFFFF, 0, *pwm))


_INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1), "uint8_t": (0, 2**8 - 1), "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1), "int32_t": (-(2**31), 2**31 - 1), "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1), "uint64_t": (0, 2**64 - 1),
}


_FLOAT_MAX = 3.4028234663852886e38


def _clamp_value(ftype: str, v: Any) -> Any:
    rng = _INT_RANGES.get(ftype)
    if rng is not None:
        try:
            f = float(v)
        except (TypeError, ValueError):
            return 0
        if not math.isfinite(f):
            return rng[1] if f > 0 else (rng[0] if f < 0 else 0)
        return max(rng[0], min(rng[1], int(f)))
    if ftype in ("float", "double"):
        try:
            f = float(v)
        except (TypeError, ValueError):
            return math.nan
        if ftype == "float" and math.isfinite(f):
            return max(-_FLOAT_MAX, min(_FLOAT_MAX, f))
        return f
    return v


def _clamp_fields(msg: Any) -> None:
    """Clamp every numeric field of pymavlink message ``msg`` to its wire type's range."""
    for name, ftype in zip(msg.fieldnames, msg.fieldtypes):  # (array_lengths is in wire order)
        v = getattr(msg, name)
        if ftype == "char":
            continue
        if isinstance(v, (list, tuple)):
            setattr(msg, name, [_clamp_value(ftype, x) for x in v])
        else:
            setattr(msg, name, _clamp_value(ftype, v))

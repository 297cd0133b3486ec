"""The mock vehicle's safety room (:class:`SafetyMixin`): the geofence and rally points it
enforces, the failures MAV_CMD_INJECT_FAILURE injects, and the autopilot's failsafes acting on
them, per flavour (PX4 or ArduCopter) with their real parameters. The geometry and the
parameter-to-action tables are pure (:mod:`~skymason.mock_autopilot.geofence`,
:mod:`~skymason.mock_autopilot.failsafe`); this room holds what couples them to the vehicle.

It runs from the flight logic at every step of sim time while the vehicle is armed
(``FlightMixin._logic`` calls :meth:`SafetyMixin._safety_logic`), so its timers have the
resolution of the vehicle's ticks (at least its telemetry rates). Failsafes act only in the
air: on the ground an armed vehicle only reports.

**Failures** (:meth:`SafetyMixin.inject_failure`; ``MAV_CMD_INJECT_FAILURE`` param1 unit,
param2 type):

- GPS / OFF: GPS_RAW_INT reports no GPS (fix type 0, no satellites, accuracies unknown),
  SYS_STATUS the GPS unhealthy. The estimate dead-reckons for the position-loss timeout (PX4
  ``EKF2_NOAID_TOUT``, 5 s; ArduPilot 5 s, the mock's), then the horizontal position is
  invalid: GLOBAL_POSITION_INT and LOCAL_POSITION_NED freeze horizontally (the altitude, from
  the barometer, stays live), modes that need a position are refused, and the failsafe leaves
  them: PX4 escalates Return -> Land -> Descend (reported AUTO.LAND: it descends where it is
  and lands), ArduCopter's EKF failsafe acts per ``FS_EKF_ACTION`` (1 Land, 2 AltHold, 3 Land
  even in STABILIZE).
- GPS / WRONG: degraded accuracy: 6 satellites, HDOP 2.5, h_acc 3 m, v_acc 5 m, and the
  reported horizontal positions carry a seeded noise of 1 m (one sigma). The autopilot flies on;
  PX4 declares its position invalid (as GPS / OFF) if 3 m exceeds ``COM_POS_FS_EPH``.
- BATTERY / WRONG: the battery reads low (12 %); BATTERY / OFF: it reads critical (6 %) and
  falls by 0.2 % a second, reaching PX4's emergency level 5 s later. Voltage (3.5 V + 0.7 mV
  per percent, per cell) and consumed charge follow the reading; the battery failsafe acts on
  it: PX4 ``COM_LOW_BAT_ACT`` at ``BAT_LOW_THR`` / ``BAT_CRIT_THR`` / ``BAT_EMERGEN_THR``;
  ArduPilot ``BATT_FS_LOW_ACT`` / ``BATT_FS_CRT_ACT`` when the voltage is below
  ``BATT_LOW_VOLT`` / ``BATT_CRT_VOLT`` for ``BATT_LOW_TIMER`` seconds, or the remaining charge
  below ``BATT_LOW_MAH`` / ``BATT_CRT_MAH``. The real drain (``battery_endurance_s``) counts the same way.
- RC_SIGNAL / OFF: the RC receiver is unhealthy in SYS_STATUS; after ``COM_RC_LOSS_T`` (PX4,
  action ``NAV_RCL_ACT``, exceptions ``COM_RCL_EXCEPT``) or ``RC_FS_TIMEOUT`` (ArduPilot, action
  ``FS_THR_ENABLE``) the RC-loss failsafe acts. PX4 ignores an RC that was already lost at arming.
- MAVLINK_SIGNAL / OFF: the vehicle is silent for good (it sends and hears nothing) and keeps
  flying; after ``COM_DL_LOSS_T`` (PX4, ``NAV_DLL_ACT``, ``COM_DLL_EXCEPT``; never in Land) or
  ``FS_GCS_TIMEOUT`` (ArduPilot, ``FS_GCS_ENABLE``) the data-link failsafe acts. A fleet outage
  is a data-link loss too. (A quiet ground station is not: its heartbeats come in wall time.)
- MOTOR / OFF: the vehicle crashes (falls, silent for good).
- ``FAILURE_TYPE_OK`` ends the unit's failure (the failsafe mode stays, as on the autopilots:
  the user switches back). Any other unit, or type, is answered ``MAV_RESULT_UNSUPPORTED``.

**Geofence**: zones uploaded as MISSION_TYPE_FENCE plus the parameters' maximum height and
distance from home (PX4 ``GF_MAX_VER_DIST``, ``GF_MAX_HOR_DIST``; ArduPilot ``FENCE_ALT_MAX``,
``FENCE_RADIUS`` with ``FENCE_TYPE`` and ``FENCE_ENABLE``). A new breach is reported
(STATUSTEXT, FENCE_STATUS) and acted on: PX4 ``GF_ACTION``, ArduPilot ``FENCE_ACTION`` (and
Land when more than 100 m beyond the fence; the backup fences re-trigger 20 m further). PX4
drops uploaded zones that do not contain home, or the flying vehicle, as PX4 does. A goto
(DO_REPOSITION) outside an enforced fence is refused.

**Rally points** (MISSION_TYPE_RALLY): RTL returns to the closest of home and the rally
points (PX4 ``RTL_TYPE`` 0; ArduPilot ``RALLY_INCL_HOME``, ``RALLY_LIMIT_KM``) and lands there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from skymason.vehicles.geo import global_to_ned
from skymason.mock_autopilot import geofence as gf
from skymason.mock_autopilot.failsafe import (
    Action, BATTERY_CRITICAL, BATTERY_EMERGENCY, BATTERY_LOW, BATTERY_OK, ardupilot_battery_action,
    ardupilot_ekf_action, ardupilot_fence_action, ardupilot_gcs_action, ardupilot_throttle_action,
    px4_battery_action, px4_battery_level, px4_geofence_action, px4_link_loss_action,
)
from skymason.mock_autopilot.modes import Behavior, FlightMode

from skymason.mock_autopilot.vehicle_config import M
from skymason.mock_autopilot.vehicle_state import VehicleState

__all__ = ["SafetyMixin", "SUPPORTED_FAILURES", "GPS_DEGRADED_H_ACC_M", "ARDUPILOT_POSITION_TIMEOUT_S"]

SUPPORTED_FAILURES: dict[int, frozenset[int]] = {
    M.FAILURE_UNIT_SENSOR_GPS: frozenset({M.FAILURE_TYPE_OK, M.FAILURE_TYPE_OFF, M.FAILURE_TYPE_WRONG}),
    M.FAILURE_UNIT_SYSTEM_BATTERY: frozenset({M.FAILURE_TYPE_OK, M.FAILURE_TYPE_OFF, M.FAILURE_TYPE_WRONG}),
    M.FAILURE_UNIT_SYSTEM_RC_SIGNAL: frozenset({M.FAILURE_TYPE_OK, M.FAILURE_TYPE_OFF}),
    M.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL: frozenset({M.FAILURE_TYPE_OK, M.FAILURE_TYPE_OFF}),
    M.FAILURE_UNIT_SYSTEM_MOTOR: frozenset({M.FAILURE_TYPE_OK, M.FAILURE_TYPE_OFF}),
}
"""The failures the mock simulates: unit -> types (the rest is MAV_RESULT_UNSUPPORTED)."""
_UNIT_NAMES = {M.FAILURE_UNIT_SENSOR_GPS: "GPS", M.FAILURE_UNIT_SYSTEM_BATTERY: "battery",
               M.FAILURE_UNIT_SYSTEM_RC_SIGNAL: "RC signal", M.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL: "MAVLink signal",
               M.FAILURE_UNIT_SYSTEM_MOTOR: "motor"}
_TYPE_NAMES = {M.FAILURE_TYPE_OK: "ok", M.FAILURE_TYPE_OFF: "off", M.FAILURE_TYPE_WRONG: "wrong"}
GPS_DEGRADED_H_ACC_M = 3.0
"""Horizontal accuracy (and noise scale: 1 m sigma) of a degraded GPS (GPS / WRONG)."""
ARDUPILOT_POSITION_TIMEOUT_S = 5.0
"""How long the ArduPilot flavour's estimate dead-reckons without GPS (the mock's value; PX4's is EKF2_NOAID_TOUT)."""
BATTERY_LOW_READING_PCT = 12.0
BATTERY_CRITICAL_READING_PCT = 6.0
BATTERY_FAILING_PCT_PER_S = 0.2
FENCE_GIVE_UP_M = 100.0
"""ArduCopter lands instead of returning when more than this far beyond the fence (AC_FENCE_GIVE_UP_DISTANCE)."""
_MANUAL_MODES = frozenset({"MANUAL", "ALTCTL", "POSCTL", "ACRO", "STABILIZED"})


@dataclass(frozen=True, slots=True)
class _SafetyConfig:
    """The safety parameters of one flavour, read once per parameter change."""

    fence: gf.Fence
    fence_action: tuple[Action, ...]
    fence_enabled: bool
    rc_timeout_s: float
    rc_action: tuple[Action, ...]
    rc_exceptions: int
    dl_timeout_s: float
    dl_action: tuple[Action, ...]
    dl_exceptions: int
    position_timeout_s: float
    position_max_error_m: float
    ekf_action: tuple[Action, ...]
    battery: tuple[float, ...]
    rally_include_home: bool
    rally_limit_m: float
    gripper_enabled: bool


class SafetyMixin(VehicleState):
    """Geofence, rally points, injected failures and the failsafes (see the module docstring)."""

    # ---------------------------------------------------------------- configuration --
    def _safety_cfg(self) -> _SafetyConfig:
        version = (self.params.version, self.mission.versions[1], self.mission.versions[2])
        if self._safety_cache[0] == version:
            cfg = self._safety_cache[1]
            assert isinstance(cfg, _SafetyConfig)
            return cfg
        self._load_lists(version[1] != self._safety_lists[0], version[2] != self._safety_lists[1])
        self._safety_lists = (version[1], version[2])
        p = self.params

        def get(key: str, default: float) -> float:
            v = p.semantic(key)
            return default if v is None or not math.isfinite(v) else v

        home = (self.spawn.north_m, self.spawn.east_m)
        if self.px4:
            height, dist = get("geofence_max_height_m", 0.0), get("geofence_max_distance_m", 0.0)
            fence = gf.Fence(self._fence_zones, height if height > 0 else math.inf, dist if dist > 0 else math.inf, home)
            gf_action = int(get("geofence_action", 2))
            cfg = _SafetyConfig(
                fence=fence, fence_action=px4_geofence_action(gf_action), fence_enabled=gf_action != 0,
                rc_timeout_s=get("rc_loss_timeout_s", 0.5), rc_action=px4_link_loss_action(int(get("rc_loss_action", 2))),
                rc_exceptions=int(get("rc_loss_exceptions", 0)),
                dl_timeout_s=get("datalink_loss_timeout_s", 10.0),
                dl_action=px4_link_loss_action(int(get("datalink_loss_action", 0))),
                dl_exceptions=int(get("datalink_loss_exceptions", 0)),
                position_timeout_s=get("position_loss_timeout_s", 5.0), position_max_error_m=get("position_max_error_m", 5.0),
                ekf_action=(Action.RTL, Action.LAND),
                battery=(get("battery_action", 0), get("battery_low_fraction", 0.15), get("battery_critical_fraction", 0.07),
                         get("battery_emergency_fraction", 0.05)),
                rally_include_home=True, rally_limit_m=0.0, gripper_enabled=bool(get("gripper_enabled", 1)),
            )
        else:
            types = int(get("geofence_types", 7))
            union = bool(int(get("geofence_options", 0)) & 2)
            fence = gf.Fence(self._fence_zones, get("geofence_max_height_m", 100.0), get("geofence_max_distance_m", 300.0),
                             home, union=union, enabled=types & 7)
            cfg = _SafetyConfig(
                fence=fence, fence_action=ardupilot_fence_action(int(get("geofence_action", 1))),
                fence_enabled=bool(get("geofence_enabled", 0)),
                rc_timeout_s=get("rc_loss_timeout_s", 1.0), rc_action=ardupilot_throttle_action(int(get("rc_loss_action", 1))),
                rc_exceptions=0, dl_timeout_s=get("datalink_loss_timeout_s", 5.0),
                dl_action=ardupilot_gcs_action(int(get("datalink_loss_action", 0))), dl_exceptions=0,
                position_timeout_s=ARDUPILOT_POSITION_TIMEOUT_S, position_max_error_m=-1.0,
                ekf_action=ardupilot_ekf_action(int(get("position_loss_action", 1))),
                battery=(get("battery_low_action", 0), get("battery_critical_action", 0), get("battery_low_volt", 10.5),
                         get("battery_critical_volt", 0.0), get("battery_low_mah", 0.0), get("battery_critical_mah", 0.0),
                         get("battery_timer_s", 10.0), get("battery_capacity_mah", 3300.0)),
                rally_include_home=bool(get("rally_include_home", 1)), rally_limit_m=get("rally_limit_m", 300.0),
                gripper_enabled=bool(get("gripper_enabled", 1)),
            )
        self._safety_cache = (version, cfg)
        return cfg

    def _to_local(self, lat: float, lon: float) -> tuple[float, float]:
        n, e, _ = global_to_ned(self.home, lat, lon, self.home.alt_m)
        return n, e

    def _load_lists(self, fence_changed: bool, rally_changed: bool) -> None:
        """Parse the stored fence and rally lists (validated on upload by the mission server)."""
        if rally_changed:
            try:
                self._rally = tuple(gf.parse_rally(self.mission.lists[2], self._to_local))
            except gf.FenceError:
                self._rally = ()
        if not fence_changed:
            return
        try:
            zones = gf.parse_fence(self.mission.lists[1], self._to_local)
        except gf.FenceError:
            zones = []
        if self.px4 and zones:  # PX4's Geofence::_updateFence checks each zone against home and the flying vehicle
            home = (self.spawn.north_m, self.spawn.east_m)
            gf_action = self.params.semantic("geofence_action")
            n, e = self._estimate_ne()
            kept = []
            for z in zones:
                if not gf.Fence((z,)).inside_zones(*home):
                    self._statustext(M.MAV_SEVERITY_CRITICAL, "Geofence invalid, doesn't contain Home position")
                elif gf_action and self.armed and not self.kin.on_ground and not gf.Fence((z,)).inside_zones(n, e):
                    self._statustext(M.MAV_SEVERITY_CRITICAL, "Geofence invalid, doesn't contain current vehicle position")
                else:
                    kept.append(z)
            zones = kept
        self._fence_zones = tuple(zones)
        self._fence_monitor.clear()

    # ------------------------------------------------------------------- estimate ----
    def _position_valid(self) -> bool:
        """The autopilot has a horizontal position estimate (see the module docstring)."""
        gps = self.failures.get(M.FAILURE_UNIT_SENSOR_GPS)
        if gps == M.FAILURE_TYPE_OFF:
            cfg = self._safety_cfg()
            return self._t - self._failure_since[M.FAILURE_UNIT_SENSOR_GPS] < cfg.position_timeout_s
        if gps == M.FAILURE_TYPE_WRONG and self.px4:
            limit = self._safety_cfg().position_max_error_m
            return not (limit >= 0 and GPS_DEGRADED_H_ACC_M > limit)
        return True

    def _estimate_ne(self) -> tuple[float, float]:
        """The horizontal position the autopilot believes (frozen while it has none)."""
        if self._frozen_ne is not None:
            return self._frozen_ne
        return self.kin.north, self.kin.east

    def _estimate_ned(self, noisy: bool = True) -> tuple[float, float, float]:
        """The reported position (local NED): the estimate, with a degraded GPS's noise."""
        n, e = self._estimate_ne()
        if noisy and self._frozen_ne is None:
            dn, de = self._gps_noise()
            n, e = n + dn, e + de
        return n, e, self.kin.down

    def _gps_noise(self) -> tuple[float, float]:
        """A degraded GPS's horizontal error now (1 m sigma, seeded), else none."""
        if self.failures.get(M.FAILURE_UNIT_SENSOR_GPS) != M.FAILURE_TYPE_WRONG:
            return 0.0, 0.0
        s = GPS_DEGRADED_H_ACC_M / 3.0
        return self._gps_rng.gauss(0.0, s), self._gps_rng.gauss(0.0, s)

    def _gps_fix(self) -> tuple[int, int, int, int, int, int]:
        """GPS_RAW_INT's ``(fix_type, satellites, eph, epv, h_acc mm, v_acc mm)`` now."""
        gps = self.failures.get(M.FAILURE_UNIT_SENSOR_GPS)
        if gps == M.FAILURE_TYPE_OFF:
            return M.GPS_FIX_TYPE_NO_GPS, 0, 65535, 65535, 0, 0
        if gps == M.FAILURE_TYPE_WRONG:
            return M.GPS_FIX_TYPE_3D_FIX, 6, 250, 400, round(GPS_DEGRADED_H_ACC_M * 1000), 5000
        return M.GPS_FIX_TYPE_3D_FIX, 14, 70, 110, 400, 600

    def _mode_can_run(self, mode: FlightMode) -> bool:
        return not mode.needs_position or self._position_valid()

    def _mode_refusal(self, mode: FlightMode) -> int | None:
        """The MAV_RESULT refusing a switch to ``mode`` now (with the autopilot's STATUSTEXT), or None."""
        if self._mode_can_run(mode):
            return None
        if self.px4:
            self._statustext(M.MAV_SEVERITY_CRITICAL, f"Switching to {mode.name} is currently not available")
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        self._statustext(M.MAV_SEVERITY_WARNING, f"Mode change to {mode.name} failed: requires position")
        return M.MAV_RESULT_FAILED

    def _arm_refusal(self) -> int | None:
        """Why arming is refused by a failure, the fence or the position estimate, or None."""
        if not self._mode_can_run(self.mode):
            if self.px4:
                self._statustext(M.MAV_SEVERITY_CRITICAL, f"Arming denied: {self.mode.name} requires a position estimate")
                return M.MAV_RESULT_DENIED
            self._statustext(M.MAV_SEVERITY_CRITICAL, "Arm: Need Position Estimate")
            return M.MAV_RESULT_FAILED
        cfg = self._safety_cfg()
        if not self.px4 and cfg.fence_enabled:
            n, e = self._estimate_ne()
            breached = cfg.fence.breaches(n, e, -self.kin.down)
            if breached:
                self._statustext(M.MAV_SEVERITY_CRITICAL, f"Arm: Vehicle breaching {gf.breach_names(breached)}")
                return M.MAV_RESULT_FAILED
        return None

    def _on_armed(self) -> None:
        """Arming state the failsafes compare against (PX4: RC lost at arming, battery level at arming)."""
        self._rc_lost_at_arming = M.FAILURE_UNIT_SYSTEM_RC_SIGNAL in self.failures
        self._battery_level_at_arming = self._battery_level(self._safety_cfg())
        self._battery_acted = self._battery_level_at_arming

    def _fence_refusal(self, n: float, e: float, d: float) -> int | None:
        """A goto target outside an enforced fence: refused (PX4 "Reposition is outside geofence",
        ArduCopter's guided destination check), or None."""
        cfg = self._safety_cfg()
        if not cfg.fence_enabled or cfg.fence.contains(n, e, -d):
            return None
        if self.px4:
            self._statustext(M.MAV_SEVERITY_CRITICAL, "Reposition is outside geofence")
            return M.MAV_RESULT_DENIED
        self._statustext(M.MAV_SEVERITY_WARNING, "Destination outside fence")
        return M.MAV_RESULT_FAILED

    def _gripper_enabled(self) -> bool:
        return self._safety_cfg().gripper_enabled

    # --------------------------------------------------------------------- battery ---
    def _reported_battery_pct(self) -> float:
        """What the battery reads: the real charge, or an injected failure's lower reading."""
        pct = self._battery_pct()
        bat = self.failures.get(M.FAILURE_UNIT_SYSTEM_BATTERY)
        if bat == M.FAILURE_TYPE_WRONG:
            pct = min(pct, BATTERY_LOW_READING_PCT)
        elif bat == M.FAILURE_TYPE_OFF:
            since = self._t - self._failure_since[M.FAILURE_UNIT_SYSTEM_BATTERY]
            pct = min(pct, max(0.0, BATTERY_CRITICAL_READING_PCT - BATTERY_FAILING_PCT_PER_S * since))
        return pct

    def _battery_volts(self) -> float:
        return (14000 + 28 * self._reported_battery_pct()) / 1000.0

    def _battery_level(self, cfg: _SafetyConfig) -> int:
        """The battery warning level of the reading (ArduPilot: by voltage or by charge, whichever is worse)."""
        volt_level, mah_level = self._battery_levels(cfg)
        return max(volt_level, mah_level)

    def _battery_levels(self, cfg: _SafetyConfig) -> tuple[int, int]:
        """PX4: (level, level); ArduPilot: (the level by BATT_LOW/CRT_VOLT, the level by BATT_LOW/CRT_MAH)."""
        pct = self._reported_battery_pct()
        if self.px4:
            _, low, crit, emerg = cfg.battery
            level = px4_battery_level(pct / 100.0, low, crit, emerg)
            return level, level
        _, _, low_v, crit_v, low_mah, crit_mah, _, capacity = cfg.battery
        volts, mah = self._battery_volts(), capacity * pct / 100.0
        by_volts = BATTERY_CRITICAL if crit_v > 0 and volts < crit_v else (BATTERY_LOW if low_v > 0 and volts < low_v else BATTERY_OK)
        by_mah = BATTERY_CRITICAL if crit_mah > 0 and mah < crit_mah else (BATTERY_LOW if low_mah > 0 and mah < low_mah else BATTERY_OK)
        return by_volts, by_mah

    def _battery_charge_state(self) -> int:
        """BATTERY_STATUS.charge_state now."""
        level = self._battery_level(self._safety_cfg())
        return {BATTERY_OK: M.MAV_BATTERY_CHARGE_STATE_OK, BATTERY_LOW: M.MAV_BATTERY_CHARGE_STATE_LOW,
                BATTERY_CRITICAL: M.MAV_BATTERY_CHARGE_STATE_CRITICAL,
                BATTERY_EMERGENCY: M.MAV_BATTERY_CHARGE_STATE_EMERGENCY}[level]

    def _battery_capacity_mah(self) -> float:
        return 5000.0 if self.px4 else self._safety_cfg().battery[-1]

    # ------------------------------------------------------------------ telemetry ----
    def _sensor_health(self, health: int) -> int:
        """SYS_STATUS health bits with the injected failures' sensors unhealthy."""
        if M.FAILURE_UNIT_SENSOR_GPS in self.failures:
            health &= ~M.MAV_SYS_STATUS_SENSOR_GPS
            if not self._position_valid():
                health &= ~M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
        if M.FAILURE_UNIT_SYSTEM_RC_SIGNAL in self.failures:
            health &= ~M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
        if self._battery_level(self._safety_cfg()) >= BATTERY_CRITICAL:
            health &= ~M.MAV_SYS_STATUS_SENSOR_BATTERY
        return health

    def _failsafe_active(self) -> bool:
        """A failsafe holds the vehicle now: it is in the mode a failsafe switched it to, until a
        mode change or disarming (HEARTBEAT system_status CRITICAL, as both autopilots report it)."""
        return self.armed and self._failsafe_mode is self.mode

    def _build_fence_status(self) -> None:
        mon = self._fence_monitor
        b = mon.breached
        kind = M.FENCE_BREACH_NONE if not b else (M.FENCE_BREACH_MAXALT if b == gf.BREACH_ALTITUDE else M.FENCE_BREACH_BOUNDARY)
        t = int((mon.since_s - self._t0) * 1000) & 0xFFFFFFFF if mon.count else 0
        self._emit(self._mav.fence_status_encode(int(bool(b)), min(mon.count, 65535), kind, t, M.FENCE_MITIGATE_NONE))

    # --------------------------------------------------------------------- failures --
    def inject_failure(self, unit: int, ftype: int, now_s: float | None = None) -> int:
        """Inject (or with FAILURE_TYPE_OK end) a failure; returns the MAV_RESULT. No
        authorisation here: MAV_CMD_INJECT_FAILURE checks its source before calling this."""
        now = self._t if now_s is None else now_s
        types = SUPPORTED_FAILURES.get(unit)
        if types is None or ftype not in types:
            what = _UNIT_NAMES.get(unit, f"unit {unit}")
            self._statustext(M.MAV_SEVERITY_WARNING, f"Unsupported failure: {what} type {ftype}")
            return M.MAV_RESULT_UNSUPPORTED
        name = _UNIT_NAMES[unit]
        if ftype == M.FAILURE_TYPE_OK:
            if self.failures.pop(unit, None) is not None:
                self._failure_since.pop(unit, None)
                self._statustext(M.MAV_SEVERITY_INFO, f"Failure injection: {name} ok")
            return M.MAV_RESULT_ACCEPTED
        if unit == M.FAILURE_UNIT_SYSTEM_MOTOR:
            self._pending = "crash"
        elif unit == M.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL:
            self._pending = "link_off"
        if self.failures.get(unit) != ftype:
            self.failures[unit] = ftype
            self._failure_since[unit] = now
        self._statustext(M.MAV_SEVERITY_WARNING, f"Failure injection: {name} {_TYPE_NAMES.get(ftype, ftype)}")
        return M.MAV_RESULT_ACCEPTED

    # ------------------------------------------------------------------------ RTL -----
    def _rtl_point(self) -> tuple[float, float]:
        """Where RTL returns and lands (north, east): the closest of home and the rally points."""
        cfg = self._safety_cfg()
        home = (self.spawn.north_m, self.spawn.east_m)
        return gf.return_point(self._estimate_ne(), home, self._rally, include_home=cfg.rally_include_home,
                               limit_m=cfg.rally_limit_m)

    # ---------------------------------------------------------------- the failsafes --
    def _safety_logic(self, now_s: float) -> None:
        """One step of the estimate, the fence and the failsafes (at every step of sim time;
        they act only in the air; see the module docstring)."""
        cfg = self._safety_cfg()
        k = self.kin
        airborne = not k.on_ground
        # position estimate
        if self._position_valid():
            if self._frozen_ne is not None:
                self._frozen_ne = None
                self._statustext(M.MAV_SEVERITY_INFO, "Position estimate recovered")
            self._fs_latched.discard("position")
        else:
            if self._frozen_ne is None:
                self._frozen_ne = (k.north, k.east)
            if airborne and not self._mode_can_run(self.mode) or (
                    not self.px4 and airborne and int(self.params.semantic("position_loss_action") or 1) == 3
                    and self.mode.behavior is not Behavior.LAND):
                why = "No global position" if self.px4 else "EKF Failsafe"
                self._act("position", cfg.ekf_action, why)
        # geofence
        if cfg.fence_enabled and cfg.fence.active and airborne:
            n, e = self._estimate_ne()
            new = self._fence_monitor.update(cfg.fence, n, e, -k.down, now_s)
            if new:
                self._build_fence_status()
                chain = cfg.fence_action
                if not self.px4 and cfg.fence.distance_outside(n, e, -k.down) > FENCE_GIVE_UP_M and chain[0] is not Action.WARN:
                    chain = (Action.LAND,)
                what = gf.breach_names(new)
                self._fs_latched.discard("fence")  # a new breach acts again
                self._act("fence", chain, f"{what} breached" if not self.px4 else "Geofence violation")
            elif self._fence_monitor.breached == 0 and "fence" in self._fs_latched:
                self._fs_latched.discard("fence")
                self._build_fence_status()
        # battery
        if airborne:
            self._battery_logic(cfg, now_s)
        # RC signal
        rc_since = self._failure_since.get(M.FAILURE_UNIT_SYSTEM_RC_SIGNAL)
        rc_lost = rc_since is not None and now_s - rc_since >= cfg.rc_timeout_s and not (self.px4 and self._rc_lost_at_arming)
        if rc_lost and airborne and not self._excepted(cfg.rc_exceptions):
            chain = cfg.rc_action
            if self.px4 and int(self.params.semantic("rc_loss_action") or 0) == 7 and self.mode.name not in _MANUAL_MODES:
                chain = (Action.NONE,)
            self._act("rc", chain, "Manual control lost" if self.px4 else "Radio Failsafe", once=True)
        elif rc_since is None:
            self._fs_latched.discard("rc")
        # data link
        if self.is_silent(now_s):
            if self._silent_since is None:
                self._silent_since = now_s
        else:
            self._silent_since = None
            self._fs_latched.discard("datalink")
        dl_lost = self._silent_since is not None and now_s - self._silent_since >= cfg.dl_timeout_s
        if dl_lost and airborne and not self._excepted(cfg.dl_exceptions) and not (self.px4 and self.mode.behavior is Behavior.LAND):
            self._act("datalink", cfg.dl_action, "Connection to ground station lost" if self.px4 else "GCS Failsafe", once=True)

    def _excepted(self, mask: int) -> bool:
        """PX4's COM_RCL_EXCEPT / COM_DLL_EXCEPT: bit 0 Mission, bit 1 auto modes, bit 2 Offboard."""
        b = self.mode.behavior
        if b is Behavior.MISSION:
            return bool(mask & 1)
        if b in (Behavior.TAKEOFF, Behavior.LAND, Behavior.RTL) or (b is Behavior.HOLD and self.mode.name in ("HOLD", "AUTO_READY")):
            return bool(mask & 2)
        if b is Behavior.SETPOINT:
            return bool(mask & 4)
        return False

    def _battery_logic(self, cfg: _SafetyConfig, now_s: float) -> None:
        level = self._battery_level(cfg)
        if self.px4:
            if level < self._battery_acted:
                self._battery_acted = level  # the reading recovered: a later drop acts again
            if level > self._battery_acted:
                self._battery_acted = level
                action = int(cfg.battery[0]) if level > self._battery_level_at_arming else 0
                text = {BATTERY_LOW: "Low battery level! Return advised", BATTERY_CRITICAL: "Critical battery level!",
                        BATTERY_EMERGENCY: "Emergency battery level!"}[level]
                self._fs_latched.discard("battery")
                self._act("battery", px4_battery_action(action, level), text)
            return
        # ArduPilot: a voltage below its threshold for BATT_LOW_TIMER seconds, or a remaining charge
        # below its threshold at once, triggers; the failsafe latches (it only gets worse)
        by_volts, by_mah = self._battery_levels(cfg)
        if by_volts > self._battery_acted:
            if self._battery_since is None or self._battery_since[0] != by_volts:
                self._battery_since = (by_volts, now_s)
            if now_s - self._battery_since[1] < cfg.battery[6]:
                by_volts = self._battery_acted  # not for long enough yet
        else:
            self._battery_since = None
        level = max(by_volts, by_mah)
        if level <= self._battery_acted:
            return
        self._battery_acted = level
        action = int(cfg.battery[0] if level == BATTERY_LOW else cfg.battery[1])
        kind = "low" if level == BATTERY_LOW else "critical"
        used = cfg.battery[7] * (100.0 - self._reported_battery_pct()) / 100.0
        self._fs_latched.discard("battery")
        self._act("battery", ardupilot_battery_action(action), f"Battery 1 is {kind} {self._battery_volts():.2f}V used {used:.0f} mAh")

    def _act(self, cause: str, chain: tuple[Action, ...], why: str, *, once: bool = False) -> None:
        """Run the first action of ``chain`` that can run; ``once``: only on the first call until
        the cause clears (``_fs_latched``)."""
        if once and cause in self._fs_latched:
            return
        for action in chain:
            if action is Action.NONE:
                return
            if action is Action.WARN:
                self._fs_latched.add(f"{cause}_warn")
                self._statustext(M.MAV_SEVERITY_WARNING, why)
                return
            if action in (Action.TERMINATE, Action.DISARM):
                self._fs_latched.add(cause)
                self._statustext(M.MAV_SEVERITY_EMERGENCY, f"{why}: {'flight termination' if action is Action.TERMINATE else 'disarming'}")
                self._disarm(force=True)
                return
            mode = self._mode_for(action)
            if mode is None or not self._mode_can_run(mode):
                continue
            self._fs_latched.add(cause)
            self._statustext(M.MAV_SEVERITY_CRITICAL, f"{why}: {mode.name}")
            if self.mode is not mode:
                self._set_mode(mode)
            self._failsafe_mode = mode
            return

    def _mode_for(self, action: Action) -> FlightMode | None:
        m = self.modes
        if action is Action.RTL:
            return m.rtl
        if action is Action.LAND:
            return m.land
        if action is Action.HOLD:
            return m.hold if self.px4 else m.by_name.get("LOITER")
        if action is Action.BRAKE:
            return m.by_name.get("BRAKE")
        if action is Action.ALT_HOLD:
            return m.by_name.get("ALT_HOLD")
        return None  # SMART_RTL: not in the mock

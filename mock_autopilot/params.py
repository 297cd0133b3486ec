"""A minimal parameter store with PX4-like and ArduPilot-like parameter sets.

Parameters that the mock uses are tied to a *semantic key* (``takeoff_alt_m``,
``horizontal_speed_m_s``, ...); setting one with PARAM_SET changes the vehicle's behaviour.
The others are there so that clients find what they look for (``MAV_SYS_ID``, ...).
Names, types and defaults are the autopilots' own (PX4 v1.14+, ArduCopter 4.5+), except
where the mock's vehicle is set up differently (its speeds and heights come from
:class:`~skymason.mock_autopilot.vehicle_config.VehicleConfig`; the gripper is configured and
failure injection enabled); the package README's *Parameters* table lists each one, its real
and mock default and its effect. The geofence, failsafe and rally parameters are read by
:mod:`~skymason.mock_autopilot.safety` through their semantic keys.

Units: PX4 parameters are SI (metres, m/s, seconds). ArduPilot ones keep ArduPilot's units
(``WPNAV_SPEED`` in cm/s, ``RTL_ALT`` in cm, ...); ``scale`` converts to SI.

Wire encoding of integer parameters in PARAM_VALUE.param_value (a float): PX4 uses the
*bytewise* encoding (the int32's bytes reinterpreted as a float; the mock then advertises
``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``), ArduPilot casts (``PARAM_ENCODE_C_CAST``).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable
from dataclasses import dataclass

from skymason.mock_autopilot.errors import ConfigError
from skymason.mock_autopilot.vehicle_config import GRIP_GRAB_PWM, GRIP_NEUTRAL_PWM, GRIP_RELEASE_PWM

__all__ = ["ParamSpec", "ParamStore", "px4_params", "ardupilot_params", "MAV_PARAM_TYPE_INT32", "MAV_PARAM_TYPE_REAL32"]

MAV_PARAM_TYPE_UINT8 = 1
MAV_PARAM_TYPE_INT8 = 2
MAV_PARAM_TYPE_INT16 = 4
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9
_INT_TYPES = {MAV_PARAM_TYPE_UINT8: (0, 255), MAV_PARAM_TYPE_INT8: (-128, 127), MAV_PARAM_TYPE_INT16: (-32768, 32767), MAV_PARAM_TYPE_INT32: (-(2**31), 2**31 - 1)}
_F = struct.Struct("<f")
_I = struct.Struct("<i")


@dataclass(frozen=True, slots=True)
class ParamSpec:
    """One parameter: ``name`` (<= 16 chars), MAV_PARAM_TYPE, default, semantic key and scale to SI."""

    name: str
    ptype: int
    default: float
    key: str | None = None
    scale: float = 1.0


class ParamStore:
    """Ordered parameters (index = order given), with PX4 bytewise or C-cast integer encoding."""

    def __init__(self, specs: Iterable[ParamSpec], *, bytewise: bool):
        self.specs: tuple[ParamSpec, ...] = tuple(specs)
        self.bytewise = bytewise
        self._index = {s.name: i for i, s in enumerate(self.specs)}
        self._by_key: dict[str, int] = {}
        for i, s in enumerate(self.specs):
            if s.key is not None:
                self._by_key.setdefault(s.key, i)
        self.version = 0
        """Counts the changes of any value (:meth:`set`): a reader may cache what it derives."""
        self._values: list[float] = []
        for s in self.specs:
            if len(s.name) > 16:
                raise ConfigError(f"parameter name {s.name!r} is longer than 16 characters")
            self._values.append(self._coerce(s, s.default))

    def __len__(self) -> int:
        return len(self.specs)

    def __contains__(self, name: str) -> bool:
        return name in self._index

    def index_of(self, name: str) -> int | None:
        return self._index.get(name)

    def get(self, name: str) -> float:
        """Current value of ``name`` in its own units; :class:`KeyError` if unknown."""
        return self._values[self._index[name]]

    def semantic(self, key: str) -> float | None:
        """Value (SI units) of the first parameter tied to ``key``, or ``None``."""
        i = self._by_key.get(key)
        return None if i is None else self._values[i] * self.specs[i].scale

    @staticmethod
    def _coerce(spec: ParamSpec, value: float) -> float:
        if spec.ptype in _INT_TYPES:
            lo, hi = _INT_TYPES[spec.ptype]
            if not math.isfinite(value):
                raise ConfigError(f"parameter {spec.name} needs an integer, got {value!r}")
            return float(max(lo, min(hi, int(round(value)))))
        return float(_F.unpack(_F.pack(value))[0])

    def set(self, name: str, value: float) -> float:
        """Set ``name`` to ``value`` (own units, rounded to its type); returns the stored value."""
        i = self._index[name]
        v = self._coerce(self.specs[i], value)
        self._values[i] = v
        self.version += 1
        return v

    def set_from_wire(self, name: str, wire_value: float, wire_type: int) -> float:
        """Apply a PARAM_SET whose float field is ``wire_value``, decoding integer encodings."""
        i = self._index[name]
        spec = self.specs[i]
        if spec.ptype in _INT_TYPES and self.bytewise and wire_type in _INT_TYPES:
            value = float(_I.unpack(_F.pack(wire_value))[0])
        else:
            value = wire_value
        return self.set(name, value)

    def wire_value(self, index: int) -> float:
        """PARAM_VALUE.param_value of parameter ``index`` (bytewise-encoded ints for PX4)."""
        spec = self.specs[index]
        v = self._values[index]
        if spec.ptype in _INT_TYPES and self.bytewise:
            wire: float = _F.unpack(_I.pack(int(v)))[0]
            return wire
        return v

    def items(self) -> list[tuple[str, float]]:
        return [(s.name, self._values[i]) for i, s in enumerate(self.specs)]


def px4_params(*, system_id: int, takeoff_alt_m: float, horizontal_speed_m_s: float, climb_rate_m_s: float, descent_rate_m_s: float) -> list[ParamSpec]:
    """A PX4-like parameter set; values in SI units."""
    R, I = MAV_PARAM_TYPE_REAL32, MAV_PARAM_TYPE_INT32
    return [
        ParamSpec("MAV_SYS_ID", I, system_id),
        ParamSpec("MAV_COMP_ID", I, 1),
        ParamSpec("MIS_TAKEOFF_ALT", R, takeoff_alt_m, "takeoff_alt_m"),
        ParamSpec("MPC_XY_CRUISE", R, horizontal_speed_m_s, "horizontal_speed_m_s"),
        ParamSpec("MPC_XY_VEL_MAX", R, 12.0),
        ParamSpec("MPC_Z_VEL_MAX_UP", R, climb_rate_m_s, "climb_rate_m_s"),
        ParamSpec("MPC_Z_VEL_MAX_DN", R, descent_rate_m_s, "descent_rate_m_s"),
        ParamSpec("MPC_LAND_SPEED", R, descent_rate_m_s),
        ParamSpec("NAV_ACC_RAD", R, 0.3, "acceptance_radius_m"),
        ParamSpec("RTL_RETURN_ALT", R, 5.0, "rtl_alt_m"),
        ParamSpec("COM_DISARM_LAND", R, 2.0, "disarm_delay_s"),
        ParamSpec("COM_RC_IN_MODE", I, 1),
        ParamSpec("SYS_FAILURE_EN", I, 1, "failure_injection_enabled"),
        ParamSpec("SYS_AUTOSTART", I, 10015),
        ParamSpec("BAT1_N_CELLS", I, 4),
        # geofence, failsafes, gripper (issue 13); real PX4 names, types and defaults (v1.14+)
        ParamSpec("GF_ACTION", I, 2, "geofence_action"),  # 0 none, 1 warning, 2 Hold, 3 Return, 4 Terminate, 5 Land
        ParamSpec("GF_MAX_HOR_DIST", R, 0.0, "geofence_max_distance_m"),  # from home; 0 = off
        ParamSpec("GF_MAX_VER_DIST", R, 0.0, "geofence_max_height_m"),  # above home; 0 = off
        ParamSpec("NAV_DLL_ACT", I, 0, "datalink_loss_action"),  # 0 off, 1 Hold, 2 Return, 3 Land, 5 Terminate, 6 Disarm
        ParamSpec("COM_DL_LOSS_T", I, 10, "datalink_loss_timeout_s"),
        ParamSpec("COM_DLL_EXCEPT", I, 0, "datalink_loss_exceptions"),  # bits: 0 Mission, 1 auto modes, 2 Offboard
        ParamSpec("NAV_RCL_ACT", I, 2, "rc_loss_action"),  # 1 Hold, 2 Return, 3 Land, 5 Terminate, 6 Disarm, 7 Hold (no failsafe)
        ParamSpec("COM_RC_LOSS_T", R, 0.5, "rc_loss_timeout_s"),
        ParamSpec("COM_RCL_EXCEPT", I, 0, "rc_loss_exceptions"),
        ParamSpec("COM_LOW_BAT_ACT", I, 0, "battery_action"),  # 0 warning, 2 Land, 3 Return at critical / Land at emergency
        ParamSpec("BAT_LOW_THR", R, 0.15, "battery_low_fraction"),
        ParamSpec("BAT_CRIT_THR", R, 0.07, "battery_critical_fraction"),
        ParamSpec("BAT_EMERGEN_THR", R, 0.05, "battery_emergency_fraction"),
        ParamSpec("EKF2_NOAID_TOUT", I, 5_000_000, "position_loss_timeout_s", 1e-6),  # microseconds of dead reckoning
        ParamSpec("COM_POS_FS_EPH", R, 5.0, "position_max_error_m"),  # -1 = off
        ParamSpec("PD_GRIPPER_EN", I, 1, "gripper_enabled"),  # real default 0: the mock's vehicle has its gripper set up
        *_skymason_params(),
    ]


def ardupilot_params(*, system_id: int, takeoff_alt_m: float, horizontal_speed_m_s: float, climb_rate_m_s: float, descent_rate_m_s: float,
                     speedup: float = 1.0) -> list[ParamSpec]:
    """An ArduCopter-like parameter set in ArduPilot units (cm, cm/s); names, types and
    defaults checked against ArduCopter SITL 4.7.0-dev (``tests/test_mock_vs_sitl.py``)."""
    R, I8, I16, I32 = MAV_PARAM_TYPE_REAL32, MAV_PARAM_TYPE_INT8, MAV_PARAM_TYPE_INT16, MAV_PARAM_TYPE_INT32
    return [
        ParamSpec("SYSID_THISMAV", MAV_PARAM_TYPE_INT16, system_id),  # (4.7-dev renamed it MAV_SYSID)
        ParamSpec("FRAME_CLASS", I8, 1),
        ParamSpec("PILOT_TKOFF_ALT", R, takeoff_alt_m * 100.0, "takeoff_alt_m", 0.01),
        ParamSpec("WPNAV_SPEED", R, horizontal_speed_m_s * 100.0, "horizontal_speed_m_s", 0.01),
        ParamSpec("WPNAV_SPEED_UP", R, climb_rate_m_s * 100.0, "climb_rate_m_s", 0.01),
        ParamSpec("WPNAV_SPEED_DN", R, descent_rate_m_s * 100.0, "descent_rate_m_s", 0.01),
        ParamSpec("WPNAV_RADIUS", R, 30.0, "acceptance_radius_m", 0.01),
        ParamSpec("LAND_SPEED", I16, round(descent_rate_m_s * 100.0), "land_speed_m_s", 0.01),  # below 10 m
        ParamSpec("WPNAV_ACCEL", R, 250.0),  # read only in effect: the mock has no acceleration
        ParamSpec("RTL_ALT", I32, 500, "rtl_alt_m", 0.01),
        ParamSpec("DISARM_DELAY", I8, 2, "disarm_delay_s"),
        ParamSpec("SIM_SPEEDUP", R, speedup),
        ParamSpec("GUID_TIMEOUT", R, 3.0),  # read only in effect: the mock's setpoint timeout is 3 s
        ParamSpec("FS_GCS_ENABLE", I8, 0, "datalink_loss_action"),  # 0 off, 1 RTL, 3 SmartRTL/RTL, 4 SmartRTL/Land, 5 Land, 7 Brake/Land
        ParamSpec("ARMING_CHECK", I32, 1),
        # geofence, failsafes, rally points, gripper (issue 13); real ArduCopter names, types and defaults (4.5+)
        ParamSpec("FENCE_ENABLE", I8, 0, "geofence_enabled"),
        ParamSpec("FENCE_TYPE", I8, 7, "geofence_types"),  # bits: 1 max altitude, 2 circle around home, 4 polygons/circles
        ParamSpec("FENCE_ACTION", I8, 1, "geofence_action"),  # 0 report, 1 RTL or Land, 2 Land, 3 SmartRTL/RTL/Land, 4 Brake/Land, 5 SmartRTL/Land
        ParamSpec("FENCE_ALT_MAX", R, 100.0, "geofence_max_height_m"),
        ParamSpec("FENCE_RADIUS", R, 300.0, "geofence_max_distance_m"),
        ParamSpec("FENCE_OPTIONS", I16, 0, "geofence_options"),  # bit 1: the union of the inclusion zones
        ParamSpec("FS_GCS_TIMEOUT", R, 5.0, "datalink_loss_timeout_s"),
        ParamSpec("FS_THR_ENABLE", I8, 1, "rc_loss_action"),  # 0 off, 1 RTL, 3 Land, 4 SmartRTL/RTL, 5 SmartRTL/Land, 7 Brake/Land
        ParamSpec("RC_FS_TIMEOUT", R, 1.0, "rc_loss_timeout_s"),
        ParamSpec("BATT_FS_LOW_ACT", I8, 0, "battery_low_action"),  # 0 none, 1 Land, 2 RTL, 3/4 SmartRTL.., 5 Terminate, 7 Brake/Land
        ParamSpec("BATT_FS_CRT_ACT", I8, 0, "battery_critical_action"),
        ParamSpec("BATT_LOW_VOLT", R, 10.5, "battery_low_volt"),
        ParamSpec("BATT_CRT_VOLT", R, 0.0, "battery_critical_volt"),
        ParamSpec("BATT_LOW_MAH", R, 0.0, "battery_low_mah"),
        ParamSpec("BATT_CRT_MAH", R, 0.0, "battery_critical_mah"),
        ParamSpec("BATT_LOW_TIMER", I8, 10, "battery_timer_s"),
        ParamSpec("BATT_CAPACITY", MAV_PARAM_TYPE_INT32, 3300, "battery_capacity_mah"),
        ParamSpec("FS_EKF_ACTION", I8, 1, "position_loss_action"),  # 1 Land, 2 AltHold, 3 Land even in STABILIZE
        ParamSpec("FS_EKF_THRESH", R, 0.8),  # read only in effect
        ParamSpec("FS_OPTIONS", I32, 16),  # read only in effect (the mock has no FS_OPTIONS behaviours)
        ParamSpec("RALLY_LIMIT_KM", R, 0.3, "rally_limit_m", 1000.0),
        ParamSpec("RALLY_INCL_HOME", I8, 1, "rally_include_home"),
        ParamSpec("GRIP_ENABLE", I8, 1, "gripper_enabled"),  # real default 0: the mock's vehicle has its gripper set up
        # the gripper's set-up, read only in effect: a servo gripper (GRIP_TYPE 1) and its PWMs (AP_Gripper defaults)
        ParamSpec("GRIP_TYPE", I8, 1),
        ParamSpec("GRIP_GRAB", I16, GRIP_GRAB_PWM),  # (the SERVO_OUTPUT_RAW the mock reports uses the defaults)
        ParamSpec("GRIP_RELEASE", I16, GRIP_RELEASE_PWM),
        ParamSpec("GRIP_NEUTRAL", I16, GRIP_NEUTRAL_PWM),
        ParamSpec("GRIP_REGRAB", I8, 0),
        *_skymason_params(),
    ]


def _skymason_params() -> list[ParamSpec]:
    """The mock's own parameters, in no real autopilot. ``SKM_GRASP_ACK``: 1 if the DO_GRIPPER
    ACK tells what happened to the brick (the mock's contract), 0 if it says only that the
    actuator moved (``gripper_ack="actuator"``, as PX4 and ArduPilot); skymason's adapters ask
    for it (:data:`skymason.vehicles.grasp.GRASP_ACK_PARAM`). A float, so that it reads the same
    under PX4's bytewise and ArduPilot's C-cast integer encodings; set from the vehicle's
    configuration at start-up, and a PARAM_SET changes the ACK contract."""
    return [ParamSpec("SKM_GRASP_ACK", MAV_PARAM_TYPE_REAL32, 1.0, "grasp_ack")]

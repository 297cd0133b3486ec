"""A minimal parameter store with PX4-like and ArduPilot-like parameter sets.

Parameters that the mock uses are tied to a *semantic key* (``takeoff_alt_m``,
``horizontal_speed_m_s``, ...); setting one with PARAM_SET changes the vehicle's behaviour.
The others are there so that clients find what they look for (``MAV_SYS_ID``, ...).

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
        for i, s in enumerate(self.specs):
            if s.key == key:
                return self._values[i] * s.scale
        return None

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
    ]


def ardupilot_params(*, system_id: int, takeoff_alt_m: float, horizontal_speed_m_s: float, climb_rate_m_s: float, descent_rate_m_s: float) -> list[ParamSpec]:
    """An ArduCopter-like parameter set in ArduPilot units (cm, cm/s)."""
    R, I8, I16 = MAV_PARAM_TYPE_REAL32, MAV_PARAM_TYPE_INT8, MAV_PARAM_TYPE_INT16
    return [
        ParamSpec("SYSID_THISMAV", MAV_PARAM_TYPE_INT16, system_id),
        ParamSpec("FRAME_CLASS", I8, 1),
        ParamSpec("PILOT_TKOFF_ALT", R, takeoff_alt_m * 100.0, "takeoff_alt_m", 0.01),
        ParamSpec("WPNAV_SPEED", R, horizontal_speed_m_s * 100.0, "horizontal_speed_m_s", 0.01),
        ParamSpec("WPNAV_SPEED_UP", R, climb_rate_m_s * 100.0, "climb_rate_m_s", 0.01),
        ParamSpec("WPNAV_SPEED_DN", R, descent_rate_m_s * 100.0, "descent_rate_m_s", 0.01),
        ParamSpec("WPNAV_RADIUS", R, 30.0, "acceptance_radius_m", 0.01),
        ParamSpec("LAND_SPEED", I16, round(descent_rate_m_s * 100.0)),
        ParamSpec("RTL_ALT", I16, 500, "rtl_alt_m", 0.01),
        ParamSpec("DISARM_DELAY", I8, 2, "disarm_delay_s"),
        ParamSpec("SIM_SPEEDUP", R, 1.0),
        ParamSpec("FS_GCS_ENABLE", I8, 0),
        ParamSpec("ARMING_CHECK", I16, 1),
    ]

"""Flight modes of the two heartbeat flavours and what the mock does in each.

PX4 encodes its mode in HEARTBEAT.custom_mode as ``main_mode << 16 | sub_mode << 24``
(``px4_custom_mode``), ArduCopter uses its mode number. ``MAV_CMD_DO_SET_MODE`` carries
base mode (param1, must have ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED``), custom main mode (param2)
and, for PX4, sub mode (param3); the legacy SET_MODE message carries the whole custom_mode.

Each mode maps to a :class:`Behavior` of the mock:

- ``HOLD``: hover where you are (PX4 Hold/Position/Altitude/Manual, ArduPilot LOITER/ALT_HOLD/
  STABILIZE/POSHOLD/BRAKE). PX4 DO_REPOSITION targets are flown in HOLD.
- ``SETPOINT``: follow SET_POSITION_TARGET_* messages (PX4 Offboard, ArduPilot GUIDED; GUIDED
  also flies DO_REPOSITION and NAV_TAKEOFF targets).
- ``TAKEOFF``: PX4 Takeoff: climb to the takeoff altitude, then switch to Hold.
- ``MISSION``: fly the uploaded mission (PX4 Mission, ArduPilot AUTO).
- ``LAND``: descend where you are, disarm after touchdown.
- ``RTL``: climb to the return altitude, fly over home (the spawn point) or the closest rally
  point, land there.

``FlightMode.needs_position``: the mode needs a position estimate (GPS); without one the
vehicle refuses it and its failsafe leaves it (see :mod:`~skymason.mock_autopilot.safety`).
PX4 reports its Descend (a landing without a position) as AUTO.LAND, the ``LAND`` mode here.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

__all__ = ["Behavior", "FlightMode", "ModeTable", "px4_custom_mode", "PX4_MODES", "ARDUPILOT_MODES", "mode_table"]


class Behavior(enum.Enum):
    HOLD = "hold"
    SETPOINT = "setpoint"
    TAKEOFF = "takeoff"
    MISSION = "mission"
    LAND = "land"
    RTL = "rtl"


def px4_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """PX4's custom_mode for ``main_mode``/``sub_mode`` (see PX4 ``px4_custom_mode.h``)."""
    return (main_mode << 16) | (sub_mode << 24)


@dataclass(frozen=True, slots=True)
class FlightMode:
    """A flight mode: display name, HEARTBEAT custom_mode value, behaviour in the mock, and
    whether it needs a position estimate (GPS) to run: without one the autopilot refuses to
    switch to it and leaves it for a mode that can run (PX4's mode fallback, ArduCopter's EKF
    failsafe)."""

    name: str
    custom_mode: int
    behavior: Behavior
    needs_position: bool = True


# PX4 main modes: 1 MANUAL, 2 ALTCTL, 3 POSCTL, 4 AUTO, 5 ACRO, 6 OFFBOARD, 7 STABILIZED;
# AUTO sub modes: 1 READY, 2 TAKEOFF, 3 LOITER, 4 MISSION, 5 RTL, 6 LAND.
PX4_MODES: tuple[FlightMode, ...] = (
    FlightMode("MANUAL", px4_custom_mode(1), Behavior.HOLD, needs_position=False),
    FlightMode("ALTCTL", px4_custom_mode(2), Behavior.HOLD, needs_position=False),
    FlightMode("POSCTL", px4_custom_mode(3), Behavior.HOLD),
    FlightMode("AUTO_READY", px4_custom_mode(4, 1), Behavior.HOLD),
    FlightMode("TAKEOFF", px4_custom_mode(4, 2), Behavior.TAKEOFF),
    FlightMode("HOLD", px4_custom_mode(4, 3), Behavior.HOLD),
    FlightMode("MISSION", px4_custom_mode(4, 4), Behavior.MISSION),
    FlightMode("RTL", px4_custom_mode(4, 5), Behavior.RTL),
    FlightMode("LAND", px4_custom_mode(4, 6), Behavior.LAND, needs_position=False),  # (also PX4's Descend)
    FlightMode("ACRO", px4_custom_mode(5), Behavior.HOLD, needs_position=False),
    FlightMode("OFFBOARD", px4_custom_mode(6), Behavior.SETPOINT),
    FlightMode("STABILIZED", px4_custom_mode(7), Behavior.HOLD, needs_position=False),
)

ARDUPILOT_MODES: tuple[FlightMode, ...] = (
    FlightMode("STABILIZE", 0, Behavior.HOLD, needs_position=False),
    FlightMode("ALT_HOLD", 2, Behavior.HOLD, needs_position=False),
    FlightMode("AUTO", 3, Behavior.MISSION),
    FlightMode("GUIDED", 4, Behavior.SETPOINT),
    FlightMode("LOITER", 5, Behavior.HOLD),
    FlightMode("RTL", 6, Behavior.RTL),
    FlightMode("LAND", 9, Behavior.LAND, needs_position=False),
    FlightMode("POSHOLD", 16, Behavior.HOLD),
    FlightMode("BRAKE", 17, Behavior.HOLD),
)


class ModeTable:
    """Lookup of one flavour's modes; ``initial`` is the boot mode, ``for_*`` the modes commands switch to."""

    def __init__(self, modes: tuple[FlightMode, ...], *, initial: str, hold: str, setpoint: str, takeoff: str, reposition: str, px4: bool):
        self.modes = modes
        self.px4 = px4
        self.by_custom = {m.custom_mode: m for m in modes}
        self.by_name = {m.name: m for m in modes}
        self.initial = self.by_name[initial]
        self.hold = self.by_name[hold]
        self.setpoint = self.by_name[setpoint]
        self.takeoff = self.by_name[takeoff]
        self.reposition = self.by_name[reposition]
        self.mission = next(m for m in modes if m.behavior is Behavior.MISSION)
        self.land = next(m for m in modes if m.behavior is Behavior.LAND)
        self.rtl = next(m for m in modes if m.behavior is Behavior.RTL)

    def from_command(self, param2: float, param3: float) -> FlightMode | None:
        """The mode DO_SET_MODE(param2 = custom main mode, param3 = custom sub mode) asks for."""
        try:
            main = int(param2)
            sub = int(param3) if self.px4 else 0
        except (ValueError, OverflowError):
            return None
        if self.px4:
            mode = self.by_custom.get(px4_custom_mode(main, sub))
            if mode is None and sub == 0 and main == 4:
                mode = self.hold  # "AUTO" without a sub mode: PX4 goes to Hold
            return mode
        return self.by_custom.get(main)

    def from_custom_mode(self, custom_mode: int) -> FlightMode | None:
        return self.by_custom.get(custom_mode)


def mode_table(autopilot: str) -> ModeTable:
    """The :class:`ModeTable` of ``"px4"`` or ``"ardupilot"``."""
    if autopilot == "px4":
        return ModeTable(PX4_MODES, initial="HOLD", hold="HOLD", setpoint="OFFBOARD", takeoff="TAKEOFF", reposition="HOLD", px4=True)
    return ModeTable(ARDUPILOT_MODES, initial="STABILIZE", hold="LOITER", setpoint="GUIDED", takeoff="GUIDED", reposition="GUIDED", px4=False)

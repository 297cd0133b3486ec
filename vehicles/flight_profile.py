"""How a MAVLink UAV flies the pick-and-place: heights, tolerances and timeouts.

One :class:`FlightProfile` serves both MAVLink adapters (pymavlink and MAVSDK), so they fly
the same sequences with the same numbers. Distances are metres (local NED), times mission
seconds of the vehicle's :class:`~skymason.vehicles.clock.Clock`.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any

from skymason.planner.geometry import Ned
from skymason.vehicles.base import VehicleError

from skymason.vehicles.grasp import GRASP_SOURCES

__all__ = ["FlightProfile", "apply_profile", "grasp_point"]



@dataclass(frozen=True, slots=True)
class FlightProfile:
    """``flight_alt_m``: take-off altitude above the site origin; ``arrival_tolerance_m`` /
    ``vertical_tolerance_m``: how close the position telemetry must be to call a point of
    transit reached (stock hover, safe points: 0.5 m / 0.3 m, what GPS gives);
    ``precise_tolerance_m`` / ``precise_vertical_tolerance_m``: the same at the grasp and
    release points (0.2 m / 0.05 m: placing bricks needs RTK-grade positioning);
    ``gripper_offset_m``: how far below the vehicle's position (its origin) the gripper
    point is; ``min_clearance_m``: the lowest the vehicle origin may go above the stock's
    ground (a grasp that needs less is refused with an error, before a land detector
    disarms the vehicle; 0: no check); ``grasp_height_m``: gripper height above the stock
    point at a grab;
    ``release_height_m``: gripper height above the brick pose at a release; ``approach_m``:
    height of the approach point above a slot; ``link_timeout_s``: silence that makes the
    vehicle lost; ``ack_timeout_s``: wait for a COMMAND_ACK before a resend; ``resend_s``:
    period of goto resends until arrival; ``expected_speed_m_s``: for flight time budgets;
    ``connect_timeout_s``: wait for the first heartbeat; ``ready_timeout_s``: how long start-up
    waits for the vehicle to become ready (pre-arm checks, home, a mode it needs) while it
    retries refused commands with back-off; ``grasp``: what tells whether a brick is held
    (:data:`skymason.vehicles.grasp.GRASP_SOURCES`); ``grasp_timeout_s``: how long to wait for the grasp sensor's
    report after a gripper command; ``wall_floor_s``: the least *wall-clock* seconds that the
    silence, grasp-sensor and readiness time-outs last whatever the clock's speed-up (the
    heartbeat wait gets ten times as much): at ``--speedup 20`` the 3 s link time-out would be
    0.15 s of wall time, which a busy machine stalls for; there it becomes 20 mission seconds,
    so a loaded machine makes a slower reaction to a lost vehicle, never a spurious loss."""

    flight_alt_m: float = 3.0
    arrival_tolerance_m: float = 0.5
    vertical_tolerance_m: float = 0.3
    precise_tolerance_m: float = 0.2
    precise_vertical_tolerance_m: float = 0.05
    gripper_offset_m: float = 0.0
    min_clearance_m: float = 0.0
    grasp_height_m: float = 0.2
    release_height_m: float = 0.0
    approach_m: float = 1.0
    link_timeout_s: float = 3.0
    ack_timeout_s: float = 1.5
    resend_s: float = 4.0
    expected_speed_m_s: float = 2.0
    connect_timeout_s: float = 30.0
    ready_timeout_s: float = 60.0
    grasp: str = "ack"
    grasp_timeout_s: float = 2.0
    wall_floor_s: float = 1.0

    def __post_init__(self) -> None:
        if self.grasp not in GRASP_SOURCES:
            raise ValueError(f"grasp source must be one of {', '.join(GRASP_SOURCES)}, got {self.grasp!r}")
        if self.wall_floor_s < 0:
            raise ValueError(f"wall_floor_s must be >= 0, got {self.wall_floor_s:g}")

    def floored(self, speedup: float) -> FlightProfile:
        """This profile with its time-outs raised to ``wall_floor_s`` wall seconds at a clock
        running ``speedup`` times the wall clock (mission seconds = wall seconds x speed-up);
        unchanged at ``speedup`` 1 unless a time-out is below the floor itself."""
        floor = self.wall_floor_s * speedup
        return replace(self, link_timeout_s=max(self.link_timeout_s, floor),
                       grasp_timeout_s=max(self.grasp_timeout_s, floor),
                       ready_timeout_s=max(self.ready_timeout_s, floor),
                       connect_timeout_s=max(self.connect_timeout_s, 10 * floor))


def apply_profile(target: Any, profile: FlightProfile | None, overrides: dict[str, Any],
                  speedup: float = 1.0) -> FlightProfile:
    """Resolve ``profile`` with keyword ``overrides`` (field names), floor its time-outs for a
    clock at ``speedup`` (:meth:`FlightProfile.floored`) and copy its fields onto ``target`` as
    attributes. Unknown names raise :class:`TypeError`, as a bad keyword would."""
    names = {f.name for f in fields(FlightProfile)}
    unknown = set(overrides) - names
    if unknown:
        raise TypeError(f"unknown flight profile option(s) {sorted(unknown)}; known: {sorted(names)}")
    p = replace(profile or FlightProfile(), **overrides).floored(speedup)
    for name in names:
        setattr(target, name, getattr(p, name))
    target.profile = p
    return p


def grasp_point(profile: Any, gripper_point: Ned, ground_down_m: float, uav_id: int) -> Ned:
    """Where the vehicle goes for its gripper to be at ``gripper_point`` (``gripper_offset_m``
    higher), refused if that is less than ``min_clearance_m`` above the ground at
    ``ground_down_m`` (local NED metres)."""
    target = gripper_point.above(profile.gripper_offset_m)
    clearance = ground_down_m - target.down_m
    if clearance < profile.min_clearance_m - 1e-9:
        raise VehicleError(uav_id, f"the grasp would bring the vehicle {clearance:.2f} m above the ground, below its "
                                   f"minimum clearance {profile.min_clearance_m:g} m: raise the gripper offset or the "
                                   "grasp height")
    return target

"""Positions and poses in the mission's local NED frame.

Every position in skymason is expressed in one *local NED* frame (north, east, down, metres)
whose origin is the site origin: the point on the ground the structure is described from.
Down is positive towards the ground, so a point 2 m above the origin has ``down_m == -2.0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["Ned", "Pose"]


@dataclass(frozen=True, slots=True)
class Ned:
    """A point in the local NED frame, in metres.

    >>> Ned(3.0, 4.0, 0.0).distance_to(Ned(0.0, 0.0, 0.0))
    5.0
    >>> Ned(1.0, 2.0, -3.0).above(2.0)
    Ned(north_m=1.0, east_m=2.0, down_m=-5.0)
    """

    north_m: float
    east_m: float
    down_m: float

    def distance_to(self, other: Ned) -> float:
        """Euclidean distance to ``other`` in metres."""
        return math.dist(
            (self.north_m, self.east_m, self.down_m),
            (other.north_m, other.east_m, other.down_m),
        )

    def horizontal_distance_to(self, other: Ned) -> float:
        """Distance to ``other`` in the horizontal (north, east) plane, metres."""
        return math.hypot(self.north_m - other.north_m, self.east_m - other.east_m)

    def above(self, height_m: float) -> Ned:
        """The point ``height_m`` metres above this one (smaller ``down_m``)."""
        return Ned(self.north_m, self.east_m, self.down_m - height_m)

    def with_down(self, down_m: float) -> Ned:
        """The same horizontal position at another depth ``down_m`` (metres)."""
        return Ned(self.north_m, self.east_m, down_m)

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.north_m, self.east_m, self.down_m)


@dataclass(frozen=True, slots=True)
class Pose:
    """A position in local NED metres plus a yaw in radians (0 = north, clockwise positive)."""

    north_m: float
    east_m: float
    down_m: float
    yaw_rad: float = 0.0

    @property
    def position(self) -> Ned:
        return Ned(self.north_m, self.east_m, self.down_m)

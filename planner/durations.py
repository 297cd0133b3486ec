"""The pick-and-place legs and the expected durations the planners believe in.

A pick-and-place (paper section III) is four atomic actions. skymason flies them as:

1. *fly-to* the stock hover point, ``hover_m`` above the stock;
2. *pick*: descend, grab, climb back (``pick_s`` seconds per attempt, fails with ``p``);
3. *fly-to* the safe point of the brick's segment;
4. *place*: fly to the approach point ``approach_m`` above the brick's slot, descend,
   release, climb (``place_s`` per attempt, fails with ``p``).

Pick and place are retried until they succeed, so the expected number of attempts is
``1 / (1 - p)``. Flights are straight lines at ``cruise_speed_m_s``, or, with a
:class:`~skymason.planner.flight_model.FlightModel` (``flight``, fitted to a vehicle by
``skymason calibrate``), that model's accelerating, settling legs. All times are seconds,
distances metres, points local NED.
"""

from __future__ import annotations

from dataclasses import dataclass

from skymason.planner.flight_model import FlightModel
from skymason.planner.geometry import Ned
from skymason.planner.structure import Brick, Structure

__all__ = ["DurationModel", "stock_hover", "slot_approach"]


def stock_hover(structure: Structure, hover_m: float = 2.0) -> Ned:
    """Where a UAV waits above the stock before a grasp (``hover_m`` above the stock point)."""
    return structure.stock.above(hover_m)


def slot_approach(brick: Brick, approach_m: float = 1.0) -> Ned:
    """The point ``approach_m`` metres above the brick's slot, from which it is released."""
    return brick.pose.position.above(approach_m)


@dataclass(frozen=True, slots=True)
class DurationModel:
    """Expected durations of the pick-and-place legs.

    >>> m = DurationModel(cruise_speed_m_s=2.0, pick_s=4.0, place_s=4.0, fail_prob=0.25)
    >>> round(m.expected_pick_s, 3)
    5.333
    """

    cruise_speed_m_s: float = 2.0
    pick_s: float = 4.2
    place_s: float = 4.2
    fail_prob: float = 0.25
    hover_m: float = 2.0
    approach_m: float = 1.0
    flight: FlightModel | None = None
    """Measured leg durations (``None``: straight lines at ``cruise_speed_m_s``)."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.fail_prob < 1.0:
            raise ValueError(f"failure probability must be in [0, 1), got {self.fail_prob}")
        if self.cruise_speed_m_s <= 0 or self.pick_s < 0 or self.place_s < 0:
            raise ValueError("speeds must be positive and durations non-negative")

    @property
    def expected_attempts(self) -> float:
        return 1.0 / (1.0 - self.fail_prob)

    @property
    def expected_pick_s(self) -> float:
        return self.pick_s * self.expected_attempts

    @property
    def expected_place_s(self) -> float:
        return self.place_s * self.expected_attempts

    def flight_s(self, a: Ned, b: Ned) -> float:
        """Flight time from ``a`` to ``b``, seconds: the :attr:`flight` model's, else a straight
        line at cruise speed."""
        if self.flight is not None:
            return self.flight.between_s(a, b)
        return a.distance_to(b) / self.cruise_speed_m_s

    def until_place_s(self, structure: Structure, brick: Brick, start: Ned) -> float:
        """Expected time from ``start`` until the UAV is at the slot, ready to release."""
        hover = stock_hover(structure, self.hover_m)
        safe = structure.safe_point(brick)
        return (
            self.flight_s(start, hover)
            + self.expected_pick_s
            + self.flight_s(hover, safe)
            + self.flight_s(safe, slot_approach(brick, self.approach_m))
        )

    def task_s(self, structure: Structure, brick: Brick, start: Ned | None = None) -> float:
        """Expected duration of a whole pick-and-place of ``brick`` from ``start``.

        ``start`` defaults to the safe point of the brick's segment (a UAV that has just
        placed a brick nearby).
        """
        s = structure.safe_point(brick) if start is None else start
        return self.until_place_s(structure, brick, s) + self.expected_place_s

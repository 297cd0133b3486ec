"""Mission metrics (paper section VI): execution time, active ratio, drops, re-allocations.

The average active ratio of eq. 19 is printed in the paper as a_i / w_i but reported as a
percentage; skymason uses ``active / (active + waiting)`` per UAV (the share of its mission
time spent executing pick-and-place actions), averaged over the UAVs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any

__all__ = ["UavStats", "MissionResult", "Span", "Work", "STATES", "CONFIRMATION_LABELS"]

CONFIRMATION_LABELS = {
    "sensor": "grasp sensor", "site": "site observation", "grasp_ack": "grasp-reporting ACK",
    "simulated": "simulation", "ack_only": "ACK only (unconfirmed)", "found": "found on the wall (an earlier run's, or the runtime's look)",
}
"""How each kind of placement confirmation (:data:`skymason.vehicles.grasp.CONFIRMATIONS`, and
``found``: placed, and reported by no UAV of this run) is named in the summary."""

STATES = ("flying", "picking", "placing", "holding", "waiting", "lost")
"""What a UAV can be doing, in its timeline (:attr:`UavStats.timeline`)."""


@dataclass(frozen=True, slots=True)
class Span:
    """UAV busy with ``state`` from ``start_s`` to ``end_s`` (mission seconds), on ``brick``."""

    start_s: float
    end_s: float
    state: str
    brick: int | None = None


@dataclass(frozen=True, slots=True)
class Work:
    """What placing ``brick`` took, measured: ``fetch_s`` for the fetch that brought it (the
    flight to the stock from wherever the UAV was, every grasp attempt, the flight to the
    wall), ``place_s`` for its place attempts (from the first one, which starts only once
    every dependency is on the wall, to the release that put it there). Seconds."""

    brick: int
    uav: int
    fetch_s: float
    place_s: float
    last_attempt_s: float  # the place attempt that put it there (it was released during it)


@dataclass(slots=True)
class UavStats:
    """Per-UAV counters; times in mission seconds."""

    uav: int
    active_s: float = 0.0
    waiting_s: float = 0.0
    picks: int = 0
    pick_fails: int = 0
    places: int = 0
    place_fails: int = 0
    dropped: int = 0
    lost: bool = False
    finished_s: float | None = None
    landed: bool = False  # its robot brought it home and down (else the mission's end does, if it can)
    timeline: list[Span] = field(default_factory=list, repr=False)
    work: list[Work] = field(default_factory=list, repr=False)
    placed_by: dict[int, str] = field(default_factory=dict, repr=False)
    """Brick -> what confirmed its placement by this UAV (:data:`skymason.vehicles.grasp.CONFIRMATIONS`)."""
    on_span: Callable[[int, Span], None] | None = field(default=None, repr=False, compare=False)

    def span(self, state: str, start_s: float, end_s: float, brick: int | None = None) -> None:
        """Record that the UAV was ``state`` from ``start_s`` to ``end_s`` (no-op if empty);
        ``on_span`` (the mission journal) hears of it."""
        if end_s > start_s:
            sp = Span(start_s, end_s, state, brick)
            self.timeline.append(sp)
            if self.on_span is not None:
                self.on_span(self.uav, sp)

    def silent_since(self, t_s: float, end_s: float) -> None:
        """The UAV was found silent at the mission's end (``end_s``), last heard at ``t_s``:
        it was lost from then on. What its timeline and counters said it did after ``t_s``
        (an action it never finished: a crash nobody reported) is taken back."""
        kept: list[Span] = []
        for sp in self.timeline:
            if sp.end_s <= t_s:
                kept.append(sp)
                continue
            cut = sp.end_s - max(sp.start_s, t_s)
            if sp.state in ("flying", "picking", "placing"):
                self.active_s = max(0.0, self.active_s - cut)
            elif sp.state in ("holding", "waiting") and sp.end_s < end_s:  # (one cut short at the end was not counted)
                self.waiting_s = max(0.0, self.waiting_s - cut)
            if sp.start_s < t_s:
                kept.append(Span(sp.start_s, t_s, sp.state, sp.brick))
        self.timeline = kept
        self.span("lost", t_s, end_s)
        self.lost = True
        self.finished_s = t_s

    def counters(self) -> dict[str, Any]:
        """The per-UAV figures of the summary (everything but the timeline and work)."""
        return {f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("timeline", "work", "placed_by", "on_span")}

    @property
    def active_ratio(self) -> float | None:
        total = self.active_s + self.waiting_s
        return self.active_s / total if total > 0 else None


@dataclass
class MissionResult:
    """What a mission achieved. ``makespan_s`` is the time the last brick was placed
    (``None`` if the structure was not completed). ``lower_bound_s`` is this run's own bound,
    computed in hindsight from what its bricks needed (it never exceeds ``makespan_s``);
    ``expected_lower_bound_s`` the bound on the *expected* makespan from the duration model
    (a lucky run can beat it)."""

    structure: str
    strategy: str
    uavs: int
    bricks: int
    placed: int
    complete: bool
    makespan_s: float | None
    lower_bound_s: float
    reallocations: int
    dropped_bricks: int
    per_uav: list[UavStats] = field(default_factory=list)
    seed: int = 0
    end_reason: str = "complete"
    extra: dict[str, Any] = field(default_factory=dict)
    expected_lower_bound_s: float | None = None
    separation_losses: int | None = None  # two UAVs' protected volumes overlapped (None: not watched)
    min_separation_m: float | None = None  # closest horizontal distance of two UAVs at one height

    @property
    def active_ratio(self) -> float:
        r = [u.active_ratio for u in self.per_uav if u.active_ratio is not None]
        return sum(r) / len(r) if r else 0.0

    @property
    def placements(self) -> list[dict[str, Any]]:
        """Each brick placed in this run: ``{"brick", "uav", "confirmed_by"}``, by brick id."""
        return sorted(({"brick": b, "uav": u.uav, "confirmed_by": by} for u in self.per_uav
                       for b, by in u.placed_by.items()), key=lambda p: p["brick"])

    @property
    def confirmations(self) -> dict[str, int]:
        """Placements per confirmation kind; ``found`` counts those no UAV of this run reported
        (``placed`` minus this run's: placed before a resume, or a release the runtime found
        on the wall, e.g. one cut short by the mission's end), kinds with none left out."""
        counts: dict[str, int] = {}
        for p in self.placements:
            counts[p["confirmed_by"]] = counts.get(p["confirmed_by"], 0) + 1
        earlier = self.placed - sum(counts.values())
        if earlier > 0:
            counts["found"] = earlier
        return counts

    @property
    def unconfirmed_placements(self) -> int:
        """Placements nothing confirmed but a gripper ACK that says only that the actuator moved."""
        return self.confirmations.get("ack_only", 0)

    @property
    def completion(self) -> str:
        """``end_reason``, qualified when the mission is complete by the records but not all of
        it was observed: ``"complete (unconfirmed: N placements by ACK only)"``."""
        n = self.unconfirmed_placements
        if self.complete and n:
            return f"{self.end_reason} (unconfirmed: {n} placement{'s' if n != 1 else ''} by ACK only)"
        return self.end_reason

    @property
    def efficiency(self) -> float | None:
        """lower bound / makespan, <= 1 (1 would be a schedule that wasted nothing of what
        this run's bricks needed; see :func:`skymason.planner.bounds.hindsight_lower_bound`)."""
        return self.lower_bound_s / self.makespan_s if self.makespan_s else None

    def summary(self) -> dict[str, Any]:
        """The JSON summary printed by ``skymason run --json``."""
        return {
            "structure": self.structure,
            "strategy": self.strategy,
            "uavs": self.uavs,
            "seed": self.seed,
            "complete": self.complete,
            "end_reason": self.end_reason,
            "completion": self.completion,
            "confirmed": self.unconfirmed_placements == 0,
            "unconfirmed_placements": self.unconfirmed_placements,
            "confirmations": self.confirmations,
            "makespan_s": None if self.makespan_s is None else round(self.makespan_s, 3),
            "active_ratio": round(self.active_ratio, 4),
            "bricks": self.bricks,
            "placed": self.placed,
            "dropped_bricks": self.dropped_bricks,
            "reallocations": self.reallocations,
            "lower_bound_s": round(self.lower_bound_s, 3),
            "expected_lower_bound_s": None if self.expected_lower_bound_s is None else round(self.expected_lower_bound_s, 3),
            "efficiency": None if self.efficiency is None else round(self.efficiency, 4),
            "separation_losses": self.separation_losses,
            "min_separation_m": None if self.min_separation_m is None else round(self.min_separation_m, 3),
            "per_uav": [
                {k: (round(v, 3) if isinstance(v, float) else v) for k, v in u.counters().items()}
                | {"active_ratio": None if u.active_ratio is None else round(u.active_ratio, 4)}
                for u in self.per_uav
            ],
            "placements": self.placements,
            **self.extra,
        }

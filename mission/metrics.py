"""Mission metrics (paper section VI): execution time, active ratio, drops, re-allocations.

The average active ratio of eq. 19 is printed in the paper as a_i / w_i but reported as a
percentage; skymason uses ``active / (active + waiting)`` per UAV (the share of its mission
time spent executing pick-and-place actions), averaged over the UAVs.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

__all__ = ["UavStats", "MissionResult"]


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

    @property
    def active_ratio(self) -> float | None:
        total = self.active_s + self.waiting_s
        return self.active_s / total if total > 0 else None


@dataclass
class MissionResult:
    """What a mission achieved. ``makespan_s`` is the time the last brick was placed
    (``None`` if the structure was not completed)."""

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

    @property
    def active_ratio(self) -> float:
        r = [u.active_ratio for u in self.per_uav if u.active_ratio is not None]
        return sum(r) / len(r) if r else 0.0

    @property
    def efficiency(self) -> float | None:
        """lower bound / makespan (1.0 would be a perfect schedule on average)."""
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
            "makespan_s": None if self.makespan_s is None else round(self.makespan_s, 3),
            "active_ratio": round(self.active_ratio, 4),
            "bricks": self.bricks,
            "placed": self.placed,
            "dropped_bricks": self.dropped_bricks,
            "reallocations": self.reallocations,
            "lower_bound_s": round(self.lower_bound_s, 3),
            "efficiency": None if self.efficiency is None else round(self.efficiency, 4),
            "per_uav": [
                {k: (round(v, 3) if isinstance(v, float) else v) for k, v in asdict(u).items()}
                | {"active_ratio": None if u.active_ratio is None else round(u.active_ratio, 4)}
                for u in self.per_uav
            ],
            **self.extra,
        }

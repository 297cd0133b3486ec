"""A lower bound on one run's makespan, computed in hindsight from what its bricks needed.

After a run we know, for every brick placed, what placing it took: the *fetch* that brought
it (the flight to the stock from wherever its UAV was, every grasp attempt, the flight to the
wall) and its *place* attempts (from the first one to the release that put it on the wall).
Those are the run's luck (how many attempts each brick took) and its flight legs, first
leg from the spawn point included. No schedule of the same work on ``n`` UAVs, this run's
included, ends before

- **work / n**: the sum of every brick's fetch and place time, over the ``n`` UAVs
  (each UAV does one thing at a time, and these stretches are disjoint on its timeline);
- **the longest chain**: E(b) = max(fetch(b) + place(b), max over b's dependencies d of
  E(d) + place(b)), since a place attempt only starts once every dependency is on the wall,
  while the fetch may overlap the dependency's placement (a risky allocation). That holds
  where a UAV is told to place only once the dependency's placement was *reported* (the
  centralized planner). Where UAVs place on what they *see* (the communication-less
  strategy), a dependency may be seen as soon as it is released, before its UAV's place
  attempt ends (a MAVLink vehicle still climbs away); there the step starts from the start of
  d's last place attempt: E(d) - last(d) + place(b).

Bricks with no measured work (already on the wall at the start, or found placed by a UAV
that was lost before it reported them) count as needing nothing, so the bound stays a bound.
It ignores everything the run wasted (failed deliveries, dropped bricks, waiting), which is
what ``efficiency = bound / makespan`` measures.

>>> from skymason.planner.assembly_graph import AssemblyGraph
>>> from skymason.planner.library import icuas2020
>>> g = AssemblyGraph(icuas2020())
>>> b = hindsight_lower_bound(g, {x: (20.0, 5.0) for x in g.deps}, n_uavs=3)
>>> abs(b.bound_s - max(b.work_s / 3, b.chain_s)) < 1e-6
True
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from skymason.planner.assembly_graph import AssemblyGraph

__all__ = ["HindsightBound", "hindsight_lower_bound"]


@dataclass(frozen=True, slots=True)
class HindsightBound:
    """``bound_s = max(work_s / n, chain_s)`` in seconds, and the chain that gives ``chain_s``
    (bricks in placement order)."""

    bound_s: float
    work_s: float
    chain_s: float
    chain: tuple[int, ...]


def hindsight_lower_bound(graph: AssemblyGraph, work: Mapping[int, tuple[float, ...]], n_uavs: int, *,
                          gated_on_reports: bool = True) -> HindsightBound:
    """The bound of the module docstring; ``work`` maps a brick to ``(fetch_s, place_s)`` or
    ``(fetch_s, place_s, last_attempt_s)``. ``gated_on_reports=False`` for UAVs that place on
    what they observe (the chain then starts each step from the dependency's last attempt).

    The result is floored to the microsecond, so that it never exceeds a makespan that was
    itself rounded to the microsecond.
    """
    if n_uavs < 1:
        raise ValueError("n_uavs must be >= 1")
    total = sum(w[0] + w[1] for w in work.values())
    earliest: dict[int, float] = {}
    released: dict[int, float] = {}  # a lower bound on when b was on the wall, for b's dependents
    via: dict[int, int | None] = {}
    for b in graph.order:  # dependencies first
        if b not in work:
            earliest[b], released[b], via[b] = 0.0, 0.0, None
            continue
        f, p = work[b][0], work[b][1]
        t, best = f + p, None
        for d in graph.deps[b]:
            if released[d] + p > t:
                t, best = released[d] + p, d
        earliest[b], via[b] = t, best
        last_attempt = work[b][2] if len(work[b]) > 2 else p
        released[b] = t if gated_on_reports else max(0.0, t - last_attempt)
    last = max(earliest, key=lambda b: (earliest[b], -b), default=None)
    chain: list[int] = []
    while last is not None and last in work:
        chain.append(last)
        last = via[last]
    chain_s = max(earliest.values(), default=0.0)
    bound = max(total / n_uavs, chain_s)
    return HindsightBound(_floor_us(bound), total, chain_s, tuple(reversed(chain)))


def _floor_us(x: float) -> float:
    return math.floor(x * 1e6) / 1e6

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

With a ``separation`` (a deconflicted run, or any run that kept the UAVs' protected volumes
apart), a third term, **the busiest work zone**: two slots *conflict* when their approach
points (:func:`~skymason.planner.durations.slot_approach`) are closer than
``separation.horizontal_m`` horizontally and ``separation.height_m`` vertically (the
protected volumes of two UAVs there overlap), and for every set of pairwise conflicting slots
(a clique of the conflict graph, :func:`conflict_cliques`) the successful releases there
happen one at a time. Each holds its UAV at the slot's approach point for its last
``e(b) = min(model.place_s, last(b))`` seconds (a simulated release hovers there for
``place_s``), so over a clique C

    makespan >= min over C of (E(b) - e(b)) + sum over C of e(b) + transitions + min over C of Q(b)

where Q(b) is the rest of b's dependency chain after b is placed (the chain rule above, run
from b's dependents). *Transitions*: after UAV A's release at a, the next release of the
clique, at b, can only start once A is out of b's protected volume, at least
``d(a, b) = min(horizontal_m - horizontal |a - b|, height_m - vertical |a - b|)`` away from
a, which takes ``d(a, b) / cruise_speed_m_s`` (no UAV flies faster than the cruise speed);
if the same UAV makes both releases, it fetches b in between (``fetch(b)``). So each release
but the first of the clique is preceded by at least the least of those from any other
release of the clique. That assumes UAVs stay in the air: a UAV that crashes right after its
release leaves the air at once (``transitions=False`` drops the term for such runs; the
sequential releases stay).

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
>>> from skymason.planner.durations import DurationModel
>>> from skymason.planner.separation import Separation
>>> w = {x: (20.0, 5.0) for x in g.deps}
>>> d = hindsight_lower_bound(g, w, n_uavs=10, separation=Separation(), model=DurationModel(place_s=4.2))
>>> len(d.zone), round(d.zone_s, 1), round(hindsight_lower_bound(g, w, n_uavs=10).bound_s, 1)  # every slot of the L conflicts
(23, 125.9, 80.0)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.durations import DurationModel, slot_approach
from skymason.planner.separation import Separation
from skymason.planner.structure import Structure

__all__ = ["HindsightBound", "hindsight_lower_bound", "slot_conflicts", "conflict_cliques", "MAX_CLIQUES"]

MAX_CLIQUES = 20_000
""":func:`conflict_cliques` lists at most this many maximal cliques (and their sizes at most
50 times the conflicting pairs); past that it gives the conflicting pairs instead."""


@dataclass(frozen=True, slots=True)
class HindsightBound:
    """``bound_s = max(work_s / n, chain_s, zone_s)`` in seconds, and the chain that gives
    ``chain_s`` (bricks in placement order). ``zone_s`` is the busiest work zone's term
    (0 without a separation) and ``zone`` its slots (the clique's bricks that were placed)."""

    bound_s: float
    work_s: float
    chain_s: float
    chain: tuple[int, ...]
    zone_s: float = 0.0
    zone: tuple[int, ...] = ()


def _conflict(a_h: float, a_d: float, sep: Separation) -> bool:
    return a_h < sep.horizontal_m and a_d < sep.height_m


def slot_conflicts(structure: Structure, separation: Separation, approach_m: float = 1.0) -> dict[int, frozenset[int]]:
    """Brick -> the other bricks whose slots conflict with its own: approach points closer
    than ``separation.horizontal_m`` horizontally and ``separation.height_m`` vertically (two
    UAVs at them lose separation). Found through a grid of cells ``horizontal_m`` wide."""
    pts = {b.id: slot_approach(b, approach_m) for b in structure.bricks}
    cell = separation.horizontal_m
    grid: dict[tuple[int, int], list[int]] = {}
    for b, p in pts.items():
        grid.setdefault((math.floor(p.north_m / cell), math.floor(p.east_m / cell)), []).append(b)
    out: dict[int, set[int]] = {b: set() for b in pts}
    for (cn, ce), members in grid.items():
        near = [c for dn in (-1, 0, 1) for de in (-1, 0, 1) for c in grid.get((cn + dn, ce + de), ())]
        for b in members:
            p = pts[b]
            for c in near:
                if c != b:
                    q = pts[c]
                    if _conflict(p.horizontal_distance_to(q), abs(p.down_m - q.down_m), separation):
                        out[b].add(c)
    return {b: frozenset(cs) for b, cs in out.items()}


def conflict_cliques(graph: AssemblyGraph, separation: Separation, approach_m: float = 1.0,
                     max_cliques: int = MAX_CLIQUES) -> tuple[tuple[int, ...], ...]:
    """The maximal cliques (two slots or more, sorted) of the conflict graph of
    :func:`slot_conflicts`: sets of slots no two of which can be worked at once. Every
    conflicting pair is in one of them. If there are more than ``max_cliques`` (or they are
    very large on the whole), the conflicting pairs themselves. Computed once per graph."""
    def build() -> tuple[tuple[int, ...], ...]:
        import networkx as nx

        conf = slot_conflicts(graph.structure, separation, approach_m)
        pairs = sorted((a, b) for a, cs in conf.items() for b in cs if a < b)
        g: nx.Graph[int] = nx.Graph()
        g.add_edges_from(pairs)
        out: list[tuple[int, ...]] = []
        total = 0
        for c in nx.find_cliques(g):
            out.append(tuple(sorted(c)))
            total += len(c)
            if len(out) > max_cliques or total > 50 * len(pairs) + 1000:
                return tuple(pairs)
        return tuple(sorted(out))

    return graph.derived(("conflict-cliques", separation.radius_m, separation.height_m, approach_m, max_cliques), build)


def hindsight_lower_bound(graph: AssemblyGraph, work: Mapping[int, tuple[float, ...]], n_uavs: int, *,
                          gated_on_reports: bool = True, separation: Separation | None = None,
                          model: DurationModel | None = None, transitions: bool = True) -> HindsightBound:
    """The bound of the module docstring; ``work`` maps a brick to ``(fetch_s, place_s)`` or
    ``(fetch_s, place_s, last_attempt_s)``. ``gated_on_reports=False`` for UAVs that place on
    what they observe (the chain then starts each step from the dependency's last attempt).

    ``separation`` (with ``model``: its ``place_s``, the least time a successful release
    holds its UAV at the slot's approach point, ``approach_m`` and ``cruise_speed_m_s``)
    adds the busiest work zone's term, for runs in which the UAVs' protected volumes were
    kept apart; ``transitions=False`` leaves out the flights between its releases (for runs
    in which a UAV may have left the air at a slot: a crash).

    The result is floored to the microsecond, so that it never exceeds a makespan that was
    itself rounded to the microsecond.
    """
    if n_uavs < 1:
        raise ValueError("n_uavs must be >= 1")
    if separation is not None and model is None:
        raise ValueError("the separation term needs the duration model (place_s, approach_m, cruise speed)")
    total = sum(w[0] + w[1] for w in work.values())
    earliest: dict[int, float] = {}
    released: dict[int, float] = {}  # a lower bound on when b was on the wall, for b's dependents
    via: dict[int, int | None] = {}

    def last_of(b: int) -> float:
        w = work[b]
        return w[2] if len(w) > 2 else w[1]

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
        released[b] = t if gated_on_reports else max(0.0, t - last_of(b))
    last = max(earliest, key=lambda b: (earliest[b], -b), default=None)
    chain: list[int] = []
    while last is not None and last in work:
        chain.append(last)
        last = via[last]
    chain_s = max(earliest.values(), default=0.0)
    zone_s, zone = 0.0, tuple[int, ...]()
    if separation is not None and model is not None and work:
        zone_s, zone = _busiest_zone(graph, work, earliest, separation, model, gated_on_reports, transitions, last_of)
    bound = max(total / n_uavs, chain_s, zone_s)
    return HindsightBound(_floor_us(bound), total, chain_s, tuple(reversed(chain)), zone_s, zone)


def _busiest_zone(graph: AssemblyGraph, work: Mapping[int, tuple[float, ...]], earliest: Mapping[int, float],
                  sep: Separation, model: DurationModel, gated_on_reports: bool, transitions: bool,
                  last_of: Callable[[int], float]) -> tuple[float, tuple[int, ...]]:
    """The largest clique term of the module docstring, and its placed bricks."""
    # Q(b): the rest of b's chain once b is placed (from the end of its place)
    rest: dict[int, float] = {}
    for b in reversed(graph.order):
        if b not in work:
            continue
        step = 0.0 if gated_on_reports else last_of(b)
        rest[b] = max([0.0] + [work[c][1] - step + rest[c] for c in graph.dependents[b] if c in work])
    at = {b.id: slot_approach(b, model.approach_m) for b in graph.structure.bricks}
    best, best_zone = 0.0, tuple[int, ...]()
    for clique in conflict_cliques(graph, sep, model.approach_m):
        cs = [b for b in clique if b in work]
        if len(cs) < 2:
            continue
        e = {b: max(0.0, min(model.place_s, last_of(b))) for b in cs}
        v = sum(e.values())
        if transitions:
            into = []
            for b in cs:
                p = at[b]
                gaps = []
                for a in cs:
                    if a != b:
                        q = at[a]
                        d = min(sep.horizontal_m - p.horizontal_distance_to(q), sep.height_m - abs(p.down_m - q.down_m))
                        gaps.append(min(max(0.0, d) / model.cruise_speed_m_s, work[b][0]))
                into.append(min(gaps))
            v += sum(into) - max(into)
        v += max(0.0, min(earliest[b] - e[b] for b in cs)) + min(rest[b] for b in cs)
        if v > best:
            best, best_zone = v, tuple(cs)
    return best, best_zone


def _floor_us(x: float) -> float:
    return math.floor(x * 1e6) / 1e6

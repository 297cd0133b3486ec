"""An optimal reference schedule of the deterministic problem (p = 0, no faults), by CP-SAT.

The problem is the one the simulator runs when nothing fails, with the same duration model
(:class:`~skymason.planner.durations.DurationModel`; flights are straight lines, 3-D distance over
``cruise_speed_m_s``). One task, brick ``b`` done by UAV ``u``, is the pick-and-place of
:mod:`skymason.mission.pick_and_place`:

1. fly from ``u``'s position to the stock hover point (from its spawn point for its first
   task, else from the slot approach point of the brick it placed last);
2. pick, ``pick_s`` (one attempt);
3. fly to the safe point of ``b``'s segment, and possibly hold there;
4. the *gated* part: fly to ``b``'s slot approach point and place, ``place_s``. It may only
   start once every dependency of ``b`` has finished its place; steps 1-3 may run while a
   dependency is still being placed (a risky allocation).

Each brick is done once, by one UAV; a UAV does one task at a time. The makespan is when
the last place ends.

The inbound flight of a task depends on the previous brick of the same UAV, but only through
a sum: ``flight(approach(a), hover) + pick + flight(hover, safe(b))``. So the default
formulation (``"intervals"``) folds the flight back to the stock into the task: a task
occupies its UAV from its arrival at the hover to its return there, and the UAVs' sequences
become one optional interval per (UAV, brick) in a per-UAV ``NoOverlap``, plus a release
time (the flight from the spawn point). That is exact, and much smaller than a routing
model. The ``"circuit"`` formulation is the literal one (an ``AddCircuit`` per UAV over a
depot and the bricks, each arc carrying the transition flight); it is kept to cross-check
the other on small walls.

Both share what makes the proofs fast: the search starts from the best of several greedy
list schedules (and the caller's hint); UAVs whose spawn flights round to the same
millisecond are interchangeable, so the lower-numbered one takes the lower-ranked first brick;
every UAV is used when that provably loses nothing; and redundant constraints give the LP a
bound: each UAV works through its bricks back to back from its spawn flight (or its first
brick's earliest start) to its last brick, which saves the flight back but is followed by the
rest of its dependency chain; and by counts alone, one UAV of n does at least
ceil(bricks / n) of them.

CP-SAT works in integer milliseconds. Every duration is rounded *down* separately, so an
integer schedule exists for each real one with no larger makespan, and the solver's proven
bound is a true lower bound of the real-valued problem. The schedule the solver returns is
re-timed in floats (earliest start for its per-UAV orders); ``makespan_s`` is that float
makespan. "optimal" means CP-SAT proved the integer model optimal: the real optimum then lies
in ``[bound_s, makespan_s]``, which differ by the rounding only (at most 1 ms per rounded
duration along the critical chain).

With a ``separation`` (the protected volumes of deconfliction, :mod:`skymason.planner.separation`),
two bricks whose slot approach points are closer than ``horizontal_m`` horizontally and
``height_m`` vertically *conflict*, and their exclusive stretches (the gated parts, or only
the places) go one at a time: a ``NoOverlap`` per maximal clique of the conflict graph,
optionally with a clearance between them. The durations are the same; the pick pads are not
constrained (a deconflicted mission gives each UAV its own pad, a separation apart), and
neither are the flights between stock and wall. The schedule is re-timed in floats in the
solver's order of the conflicting stretches; the greedy starts schedule them in list order.

OR-Tools is an optional dependency (``pip install 'skymason[opt]'``), imported lazily.
"""

from __future__ import annotations

import heapq
import math
import random
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from types import ModuleType
from typing import Generic, NamedTuple, TypeVar

from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.bounds import conflict_cliques, slot_conflicts
from skymason.planner.durations import DurationModel, slot_approach, stock_hover
from skymason.planner.errors import SkymasonError
from skymason.planner.geometry import Ned
from skymason.planner.separation import Separation

__all__ = [
    "OptimalResult", "ScheduledTask", "ScheduleError", "SolverUnavailableError",
    "solve_optimal", "check_schedule", "earliest_schedule", "transition_s", "FORMULATIONS", "EXCLUSIVE", "CLEARANCES",
]

FORMULATIONS = ("intervals", "circuit")
EXCLUSIVE = ("gated", "place")
"""What of a task is exclusive at conflicting slots (with a separation): ``"gated"``, the
flight from the safe point to the slot approach point and the place; ``"place"``, the place
only."""
CLEARANCES = ("none", "least", "full")
"""What separates two exclusive stretches at conflicting slots a then b (with a separation):
``"none"``, nothing; ``"least"``, :func:`transition_s` (the least flight out of b's
protected volume, horizontally or vertically); ``"full"``, ``horizontal_m`` at cruise speed
whatever the slots (the UAV done at a flies a whole separation distance out of the work
zone before anyone else goes in)."""
TOLERANCE_S = 1e-6
"""Slack allowed by :func:`check_schedule` for float rounding, seconds."""

_MS = 1000  # integer time unit of the CP-SAT model: 1 ms


class SolverUnavailableError(SkymasonError, ImportError):
    """OR-Tools, needed for the optimal reference, is not installed."""


class ScheduleError(SkymasonError, ValueError):
    """A schedule (or per-UAV brick orders) breaks a rule of the problem."""


class ScheduledTask(NamedTuple):
    """One task of a UAV, times in seconds from the mission start.

    ``fetch_start_s``: the UAV leaves its previous position for the stock; ``place_start_s``:
    it leaves the safe point for the slot (the gated part starts); ``place_end_s``: the
    release is done.
    """

    brick: int
    fetch_start_s: float
    place_start_s: float
    place_end_s: float


Schedule = tuple[tuple[ScheduledTask, ...], ...]
"""Per UAV (index 0 = UAV 1), its tasks in the order it does them."""

_T = TypeVar("_T", int, float)  # a leg duration: float seconds, or integer milliseconds


@dataclass(frozen=True)
class OptimalResult:
    """The best schedule found and what the solver proved about the optimum.

    ``makespan_s`` is the float makespan of ``schedule``; ``bound_s`` is a proven lower bound
    of the optimum of the real-valued problem (so no feasible schedule, the simulator's
    included, ends before it); ``status`` is ``"optimal"`` (the integer model is solved to
    optimality) or ``"feasible"``; ``heuristic_makespan_s`` is the best starting schedule
    (greedy list schedules and the caller's hint) handed to the solver; ``wall_time_s`` is
    CP-SAT's own measure of its search (0 when the starting schedule already met the bound).
    The planner keeps no clock: the time limit and this figure are the solver's.
    """

    makespan_s: float
    bound_s: float
    status: str
    schedule: Schedule
    wall_time_s: float
    heuristic_makespan_s: float
    formulation: str = "intervals"
    separation: Separation | None = None
    exclusive: str = "gated"
    clearance: str = "none"
    cliques: int = 0
    """With a separation: how many cliques of conflicting slots the model keeps apart."""

    @property
    def gap(self) -> float:
        """Relative optimality gap ``(makespan - bound) / makespan``."""
        return (self.makespan_s - self.bound_s) / self.makespan_s if self.makespan_s > 0 else 0.0

    @property
    def orders(self) -> tuple[tuple[int, ...], ...]:
        """The bricks of each UAV, in order."""
        return tuple(tuple(t.brick for t in tasks) for tasks in self.schedule)


# -- the legs of the problem ---------------------------------------------------------------
@dataclass(frozen=True)
class _Legs(Generic[_T]):
    """Leg durations, either float seconds or integer milliseconds (rounded down).

    ``spawn[u]``: spawn point of UAV u to the hover; ``inbound[b]``: pick + hover to the safe
    point of b; ``gated[b]``: safe point to slot approach + place; ``back[b]``: slot approach
    of b to the hover; ``offset[b]``: where in the gated part the stretch exclusive at
    conflicting slots starts (0, or the flight to the slot for ``exclusive="place"``; in
    milliseconds rounded *up*, so that the integer model stays a relaxation); ``gap[a][b]``
    (with a separation): b's slot conflicts with a's, and b's exclusive stretch starts at
    least this long after a's ends if it comes after it (0, or the transition).
    """

    spawn: tuple[_T, ...]
    inbound: Mapping[int, _T]
    gated: Mapping[int, _T]
    back: Mapping[int, _T]
    offset: Mapping[int, _T]
    gap: Mapping[int, Mapping[int, _T]]


_Timing = tuple[int, _T, _T, _T, _T]
"""A brick's earliest-start timing: (uav index, fetch_start, hover, place_start, place_end)."""


def transition_s(a: Ned, b: Ned, separation: Separation, cruise_speed_m_s: float) -> float:
    """The least time from a UAV's release at approach point ``a`` until another can be at
    ``b`` (0 if they do not conflict): the first must be out of the second's protected volume,
    ``min(horizontal_m - horizontal |a - b|, height_m - vertical |a - b|)`` away from ``a``,
    flying at most ``cruise_speed_m_s``."""
    d = min(separation.horizontal_m - a.horizontal_distance_to(b), separation.height_m - abs(a.down_m - b.down_m))
    return max(0.0, d) / cruise_speed_m_s


def _gap_s(a: Ned, b: Ned, separation: Separation, cruise_speed_m_s: float, clearance: str) -> float:
    if clearance == "full":
        return separation.horizontal_m / cruise_speed_m_s
    return transition_s(a, b, separation, cruise_speed_m_s) if clearance == "least" else 0.0


def _legs(graph: AssemblyGraph, model: DurationModel, spawn: Sequence[Ned], place_only: bool = False,
          separation: Separation | None = None, clearance: str = "none") -> tuple[_Legs[float], _Legs[int]]:
    s = graph.structure
    hover = stock_hover(s, model.hover_m)
    fl: dict[str, dict[int, float]] = {"in": {}, "to_slot": {}, "back": {}}
    for b in s.bricks:
        safe, approach = s.safe_point(b), slot_approach(b, model.approach_m)
        fl["in"][b.id] = model.flight_s(hover, safe)
        fl["to_slot"][b.id] = model.flight_s(safe, approach)
        fl["back"][b.id] = model.flight_s(approach, hover)
    sp = [model.flight_s(p, hover) for p in spawn]
    gap: dict[int, dict[int, float]] = {}
    if separation is not None:
        at = {b.id: slot_approach(b, model.approach_m) for b in s.bricks}
        for a, others in slot_conflicts(s, separation, model.approach_m).items():
            gap[a] = {b: _gap_s(at[a], at[b], separation, model.cruise_speed_m_s, clearance) for b in others}
    real = _Legs(
        tuple(sp),
        {b: model.pick_s + f for b, f in fl["in"].items()},
        {b: f + model.place_s for b, f in fl["to_slot"].items()},
        dict(fl["back"]),
        {b: f if place_only else 0.0 for b, f in fl["to_slot"].items()},
        gap,
    )

    def ms(x: float) -> int:  # round down: the integer model must be a relaxation
        return max(0, math.floor(x * _MS))

    pick, place = ms(model.pick_s), ms(model.place_s)
    whole = _Legs(
        tuple(ms(x) for x in sp),
        {b: pick + ms(f) for b, f in fl["in"].items()},
        {b: ms(f) + place for b, f in fl["to_slot"].items()},
        {b: ms(f) for b, f in fl["back"].items()},
        # rounded up: exclusive stretches [g + offset, g + gated] shrink, never grow
        {b: min(math.ceil(f * _MS), ms(f) + place) if place_only else 0 for b, f in fl["to_slot"].items()},
        {a: {b: ms(t) for b, t in others.items()} for a, others in gap.items()},
    )
    return real, whole


def _normalise_orders(graph: AssemblyGraph, n_uavs: int,
                      orders: Iterable[Iterable[int | tuple[int, float, float, float]]]) -> list[list[int]]:
    """Per-UAV brick ids from orders of ids or of tasks; checks each brick is there once."""
    out: list[list[int]] = []
    for seq in orders:
        out.append([int(x[0]) if isinstance(x, tuple) else int(x) for x in seq])
    if len(out) != n_uavs:
        raise ScheduleError(f"expected the tasks of {n_uavs} UAVs, got {len(out)}")
    seen: dict[int, int] = {}
    for u, seq in enumerate(out, start=1):
        for b in seq:
            if b not in graph.deps:
                raise ScheduleError(f"UAV {u} has brick {b}, which is not in the structure")
            if b in seen:
                raise ScheduleError(f"brick {b} is done twice (UAV {seen[b]} and UAV {u})")
            seen[b] = u
    missing = sorted(set(graph.deps) - set(seen))
    if missing:
        raise ScheduleError(f"bricks {missing} are done by no UAV")
    return out


def _earliest(graph: AssemblyGraph, legs: _Legs[_T], orders: Sequence[Sequence[int]],
              rank: Mapping[int, int] | None = None) -> dict[int, _Timing[_T]]:
    """Earliest start timing of per-UAV orders: brick -> (uav, fetch_start, hover, place_start,
    place_end), in the order the bricks were timed. Raises :class:`ScheduleError` if the
    orders contradict the dependencies.

    With conflicting slots (``legs.gap``), the exclusive stretch of each brick (from
    ``place_start + offset`` to ``place_end``) starts after those of the conflicting bricks
    timed before it: the bricks are timed in the order of ``rank`` (e.g. a solver's), or,
    without one, the brick that could start soonest first (a serial list schedule). The
    dict's order is that order, which as a ``rank`` gives the same timing again."""
    prev: dict[int, int | None] = {}
    uav_of: dict[int, int] = {}
    succ: dict[int, list[int]] = {b: list(graph.dependents[b]) for b in graph.deps}
    for u, seq in enumerate(orders):
        for i, b in enumerate(seq):
            uav_of[b] = u
            prev[b] = seq[i - 1] if i else None
            if i:
                succ[seq[i - 1]].append(b)
    missing = {b: len(graph.deps[b]) + (prev[b] is not None) for b in graph.deps}
    topo = {b: i for i, b in enumerate(graph.order)}
    out: dict[int, _Timing[_T]] = {}

    def ready(b: int) -> tuple[float, int, int, _T, _T]:
        p = prev[b]
        fetch: _T
        hover: _T
        if p is None:
            fetch, hover = 0, legs.spawn[uav_of[b]]
        else:
            fetch = out[p][4]
            hover = fetch + legs.back[p]
        start = hover + legs.inbound[b]
        for d in graph.deps[b]:
            start = max(start, out[d][4])
        return (rank[b] if rank is not None else start, topo[b], b, fetch, hover)

    heap = [ready(b) for b, k in missing.items() if k == 0]
    heapq.heapify(heap)
    while heap:
        _, _, b, fetch, hover = heapq.heappop(heap)
        start = hover + legs.inbound[b]
        for d in graph.deps[b]:
            start = max(start, out[d][4])
        for a, gap in legs.gap.get(b, {}).items():
            if a in out:
                start = max(start, out[a][4] + gap - legs.offset[b])
        out[b] = (uav_of[b], fetch, hover, start, start + legs.gated[b])
        for c in succ[b]:
            missing[c] -= 1
            if missing[c] == 0:
                heapq.heappush(heap, ready(c))
    if len(out) != len(graph.deps):
        stuck = sorted(set(graph.deps) - set(out))
        raise ScheduleError(f"the UAV orders contradict the dependencies (bricks {stuck[:10]} can never start)")
    return out


def _rank(timing: Mapping[int, _Timing[_T]]) -> dict[int, int]:
    """The order in which :func:`_earliest` timed the bricks, as a rank."""
    return {b: i for i, b in enumerate(timing)}


def _as_schedule(orders: Sequence[Sequence[int]], timing: Mapping[int, _Timing[float]]) -> Schedule:
    return tuple(
        tuple(ScheduledTask(b, float(timing[b][1]), float(timing[b][3]), float(timing[b][4])) for b in seq)
        for seq in orders
    )


def earliest_schedule(graph: AssemblyGraph, model: DurationModel, spawn: Sequence[Ned],
                      orders: Iterable[Iterable[int]], *, separation: Separation | None = None,
                      exclusive: str = "gated", clearance: str = "none") -> Schedule:
    """The earliest-start schedule of given per-UAV brick orders (UAV k at ``spawn[k-1]``).

    Each UAV leaves for the stock as soon as its previous place ends, and starts a gated part
    as soon as it is at the safe point and the dependencies are placed; for fixed orders no
    schedule ends sooner. With a ``separation``, a gated part (or its place, ``exclusive=
    "place"``) also waits for those at conflicting slots already timed, the brick that could
    start soonest first (a list schedule: another order of the conflicting parts may end
    sooner; ``clearance``: see :data:`CLEARANCES`). Raises :class:`ScheduleError` on
    orders that miss or repeat a brick, or that contradict the dependencies.
    """
    seqs = _normalise_orders(graph, len(spawn), orders)
    _check_exclusive(exclusive, clearance)
    real, _ = _legs(graph, model, spawn, exclusive == "place", separation, clearance)
    return _as_schedule(seqs, _earliest(graph, real, seqs))


def _check_exclusive(exclusive: str, clearance: str) -> None:
    if exclusive not in EXCLUSIVE:
        raise ValueError(f"unknown exclusive stretch {exclusive!r}: one of {', '.join(EXCLUSIVE)}")
    if clearance not in CLEARANCES:
        raise ValueError(f"unknown clearance {clearance!r}: one of {', '.join(CLEARANCES)}")


def check_schedule(graph: AssemblyGraph, model: DurationModel, spawn: Sequence[Ned],
                   schedule: Iterable[Iterable[tuple[int, float, float, float]]], *,
                   separation: Separation | None = None, exclusive: str = "gated", clearance: str = "none") -> float:
    """Check a schedule independently of the solver and return its makespan (seconds).

    ``schedule`` has one list per UAV (UAV k starts at ``spawn[k-1]``) of tasks ``(brick,
    fetch_start_s, place_start_s, place_end_s)`` in the order the UAV does them. Raises
    :class:`ScheduleError` if a brick is missing or done twice, a UAV starts a task before
    its previous one ended, a leg is shorter than its flight (plus pick or place), or a gated
    part starts before a dependency's place ends. Tolerance: :data:`TOLERANCE_S`.

    With a ``separation``, also if two bricks whose slot approach points are closer than
    ``separation.horizontal_m`` horizontally and ``separation.height_m`` vertically overlap
    in time: their whole gated parts (``exclusive="gated"``: the UAV leaves the safe point
    at ``place_start_s`` and is at the slot until ``place_end_s``), or their stretches at
    the slot (``"place"``: from ``place_start_s`` plus the flight from the safe point to the
    approach point, to ``place_end_s``); with a ``clearance`` (:data:`CLEARANCES`), also if the
    later one starts sooner than that after the earlier one ends. The pick pads are not
    checked: the model's UAVs fetch from the stock hover point, and a deconflicted mission
    gives each UAV its own pad.
    """
    sched = [[ScheduledTask(*t) for t in tasks] for tasks in schedule]
    _normalise_orders(graph, len(spawn), [[t.brick for t in tasks] for tasks in sched])
    s = graph.structure
    hover = stock_hover(s, model.hover_m)
    tol = TOLERANCE_S
    end: dict[int, float] = {}
    for u, tasks in enumerate(sched, start=1):
        here, free_at = spawn[u - 1], 0.0
        for t in tasks:
            b = s.brick(t.brick)
            if not all(math.isfinite(x) for x in t[1:]):
                raise ScheduleError(f"UAV {u}, brick {t.brick}: times must be finite numbers")
            if t.fetch_start_s < free_at - tol:
                raise ScheduleError(f"UAV {u} starts brick {t.brick} at {t.fetch_start_s:.3f} s, before its "
                                    f"previous task ended ({free_at:.3f} s)")
            safe, approach = s.safe_point(b), slot_approach(b, model.approach_m)
            fetch = model.flight_s(here, hover) + model.pick_s + model.flight_s(hover, safe)
            if t.place_start_s < t.fetch_start_s + fetch - tol:
                raise ScheduleError(f"UAV {u}, brick {t.brick}: {t.place_start_s - t.fetch_start_s:.3f} s from the "
                                    f"fetch start to the place start, the flights and pick take {fetch:.3f} s")
            gated = model.flight_s(safe, approach) + model.place_s
            if t.place_end_s < t.place_start_s + gated - tol:
                took = t.place_end_s - t.place_start_s
                raise ScheduleError(f"UAV {u}, brick {t.brick}: the place takes {took:.3f} s, "
                                    f"the flight to the slot and the place take {gated:.3f} s")
            end[t.brick] = t.place_end_s
            here, free_at = approach, t.place_end_s
    for tasks in sched:
        for t in tasks:
            for d in graph.deps[t.brick]:
                if t.place_start_s < end[d] - tol:
                    raise ScheduleError(f"brick {t.brick} starts its place at {t.place_start_s:.3f} s, before its "
                                        f"dependency {d} is placed ({end[d]:.3f} s)")
    if separation is not None:
        _check_exclusive(exclusive, clearance)
        _check_separated(graph, model, sched, separation, exclusive, clearance)
    return max(end.values())


def _check_separated(graph: AssemblyGraph, model: DurationModel, sched: Sequence[Sequence[ScheduledTask]],
                     separation: Separation, exclusive: str, clearance: str) -> None:
    s = graph.structure
    span: dict[int, tuple[float, float, int]] = {}
    for u, tasks in enumerate(sched, start=1):
        for task in tasks:
            br = s.brick(task.brick)
            lead = model.flight_s(s.safe_point(br), slot_approach(br, model.approach_m)) if exclusive == "place" else 0.0
            span[task.brick] = (task.place_start_s + lead, task.place_end_s, u)
    for a, others in sorted(slot_conflicts(s, separation, model.approach_m).items()):
        for b in sorted(others):
            if a < b:
                (s0, e0, u0), (s1, e1, u1) = span[a], span[b]
                t = _gap_s(slot_approach(s.brick(a), model.approach_m), slot_approach(s.brick(b), model.approach_m),
                           separation, model.cruise_speed_m_s, clearance)
                if max(s0, s1) < min(e0, e1) + t - TOLERANCE_S:
                    what = "gated parts" if exclusive == "gated" else "places"
                    apart = f" are less than the {t:.3f} s clearance apart" if t else " overlap"
                    raise ScheduleError(f"the {what} of bricks {a} (UAV {u0}, {s0:.3f}-{e0:.3f} s) and {b} (UAV {u1}, "
                                        f"{s1:.3f}-{e1:.3f} s){apart}, at slots closer than the separation")


# -- heuristics: the solver's starting point ----------------------------------------------
def _tails(graph: AssemblyGraph, legs: _Legs[_T]) -> dict[int, _T]:
    """tail[b]: gated parts along the longest chain from b's gated start to the end."""
    tail: dict[int, _T] = {}
    for b in reversed(_topological(graph)):
        tail[b] = legs.gated[b] + max((tail[c] for c in graph.dependents[b]), default=0)
    return tail


def _heads(graph: AssemblyGraph, legs: _Legs[_T]) -> dict[int, _T]:
    """head[b]: the earliest a gated part of b can start (any UAV, dependencies chained)."""
    head: dict[int, _T] = {}
    first = min(legs.spawn)
    for b in _topological(graph):
        head[b] = max([first + legs.inbound[b]] + [head[d] + legs.gated[d] for d in graph.deps[b]])
    return head


def _topological(graph: AssemblyGraph) -> list[int]:
    return graph.topological_order()


_Candidate = tuple[list[list[int]], dict[int, int] | None]
"""Per-UAV orders, and the order in which conflicting gated parts go (``None``: the
serial list schedule of :func:`_earliest`)."""


def _list_schedule(graph: AssemblyGraph, legs: _Legs[float], key: Mapping[int, float], best_fit: bool) -> _Candidate:
    """Greedy list scheduling: the ready brick with the highest ``key`` goes to the UAV that
    can start its place first (ties: the UAV free latest if ``best_fit``, else earliest),
    after the exclusive stretches of the conflicting bricks scheduled before it."""
    n = len(legs.spawn)
    missing = {b: len(d) for b, d in graph.deps.items()}
    ready = [b for b, k in missing.items() if k == 0]
    at_hover = list(legs.spawn)
    end: dict[int, float] = {}
    orders: list[list[int]] = [[] for _ in range(n)]
    while ready:
        b = max(ready, key=lambda x: (key[x], -x))
        ready.remove(b)
        dep_end = max((end[d] for d in graph.deps[b]), default=0)
        for a, gap in legs.gap.get(b, {}).items():
            if a in end:
                dep_end = max(dep_end, end[a] + gap - legs.offset[b])
        sign = -1 if best_fit else 1
        u = min(range(n), key=lambda k: (max(at_hover[k] + legs.inbound[b], dep_end), sign * at_hover[k], k))
        start = max(at_hover[u] + legs.inbound[b], dep_end)
        end[b] = start + legs.gated[b]
        at_hover[u] = end[b] + legs.back[b]
        orders[u].append(b)
        for c in graph.dependents[b]:
            missing[c] -= 1
            if missing[c] == 0:
                ready.append(c)
    return orders, ({b: i for i, b in enumerate(end)} if legs.gap else None)


def _heuristic_orders(graph: AssemblyGraph, real: _Legs[float], seed: int, restarts: int = 60) -> list[_Candidate]:
    tail = _tails(graph, real)
    rng = random.Random(f"optimal/{seed}")
    cands = []
    for best_fit in (True, False):
        cands.append(_list_schedule(graph, real, tail, best_fit))
    for i in range(restarts):
        noisy = {b: t * (1.0 + 0.3 * rng.random()) for b, t in tail.items()}
        cands.append(_list_schedule(graph, real, noisy, bool(i % 2)))
    return cands


def _makespan(timing: Mapping[int, _Timing[_T]]) -> _T:
    return max(t[4] for t in timing.values())


def _count_loads(whole: _Legs[int], head: Mapping[int, int], tail: Mapping[int, int]) -> list[list[int]]:
    """``load[u][k]``: no schedule in which UAV u does k bricks ends sooner (integer ms).

    u starts its first brick no sooner than its spawn flight allows, then works through
    inbound + gated + back per brick; its last brick l saves the flight back but is followed
    by the rest of its chain: makespan >= spawn_u + sum of work - (back_l + gated_l - tail_l).
    Take the k - 1 cheapest other bricks and the best last one.
    """
    bricks = list(whole.inbound)
    work = {b: whole.inbound[b] + whole.gated[b] + whole.back[b] for b in bricks}
    credit = {b: whole.back[b] + whole.gated[b] - tail[b] for b in bricks}
    order = sorted(bricks, key=lambda b: work[b])
    pos = {b: i for i, b in enumerate(order)}
    prefix = [0]
    for b in order:
        prefix.append(prefix[-1] + work[b])
    best = [0]
    for k in range(1, len(bricks) + 1):
        # the k - 1 cheapest bricks other than l
        best.append(min(work[l] - credit[l] + (prefix[k - 1] if pos[l] >= k - 1 else prefix[k] - work[l])
                        for l in bricks))
    first = min(head[b] - whole.inbound[b] for b in bricks)
    return [[0] + [max(s, first) + c for c in best[1:]] for s in whole.spawn]


def _count_bound(loads: Sequence[Sequence[int]], n_bricks: int) -> int:
    """The least makespan with which the UAVs can share ``n_bricks`` at all, by counts alone
    (e.g. one of n UAVs does at least ceil(bricks / n) of them)."""
    for c in sorted({v for row in loads for v in row}):
        if sum(max(k for k, v in enumerate(row) if v <= c) for row in loads) >= n_bricks:
            return c
    raise AssertionError("unreachable: one UAV can do every brick")


def _fleet_bound(whole: _Legs[int], head: Mapping[int, int], tail: Mapping[int, int]) -> int:
    """The per-UAV bound of :func:`_count_loads` summed over a fleet that uses every UAV:
    the n first bricks are distinct (sorted pairing of spawn flights and earliest starts is
    the cheapest), and so are the n last ones (at best the n largest credits)."""
    n, bricks = len(whole.spawn), list(whole.inbound)
    starts = sorted(head[b] - whole.inbound[b] for b in bricks)[:n]
    credits = sorted((whole.back[b] + whole.gated[b] - tail[b] for b in bricks), reverse=True)[:n]
    total = sum(max(s, f) for s, f in zip(sorted(whole.spawn), starts))
    total += sum(whole.inbound[b] + whole.gated[b] + whole.back[b] for b in bricks) - sum(credits)
    return -(-total // n)  # ceil


def _identical_groups(whole: _Legs[int]) -> list[list[int]]:
    """UAVs that the integer model cannot tell apart (same rounded spawn flight)."""
    groups: dict[int, list[int]] = {}
    for u, s in enumerate(whole.spawn):
        groups.setdefault(s, []).append(u)
    return [g for g in groups.values() if len(g) > 1]


def _canonical(orders: Sequence[Sequence[int]], groups: list[list[int]], rank: Mapping[int, int]) -> list[list[int]]:
    """Relabel identical UAVs by the rank of their first brick (empty UAVs last): the form
    the symmetry breaking constraints keep."""
    out = [list(s) for s in orders]
    for g in groups:
        seqs = sorted((out[u] for u in g), key=lambda s: min((rank[b] for b in s), default=len(rank)))
        for u, s in zip(g, seqs):
            out[u] = s
    return out


# -- the CP-SAT models --------------------------------------------------------------------
def _import_cp_model() -> ModuleType:
    try:
        from ortools.sat.python import cp_model
    except ImportError as exc:
        raise SolverUnavailableError(
            "OR-Tools is needed for the optimal reference: pip install 'skymason[opt]'") from exc
    return cp_model


def _fill_every_uav(orders: Sequence[Sequence[int]]) -> list[list[int]]:
    """Give each idle UAV the last brick of a UAV that has two or more (see
    :func:`_all_used_dominates`: the makespan does not grow)."""
    out = [list(s) for s in orders]
    while True:
        idle = [u for u, s in enumerate(out) if not s]
        donor = max(range(len(out)), key=lambda u: len(out[u]))
        if not idle or len(out[donor]) < 2:
            return out
        out[idle[0]].append(out[donor].pop())


def _all_used_dominates(whole: _Legs[int], n_bricks: int) -> bool:
    """True if some optimal schedule of the integer model uses every UAV.

    Take an optimal schedule with an idle UAV v and a UAV u with two or more bricks, and give
    u's last brick l to v. u was at the hover for l no sooner than min spawn + min work (one
    whole task done before); if v's spawn flight is no longer than that, v can be at the safe
    point, brick in hand, as soon as u was, and place l at the same time: nothing else moves.
    """
    work = min(whole.inbound[b] + whole.gated[b] + whole.back[b] for b in whole.inbound)
    return len(whole.spawn) <= n_bricks and max(whole.spawn) <= min(whole.spawn) + work


def solve_optimal(
    graph: AssemblyGraph,
    model: DurationModel,
    n_uavs: int,
    *,
    spawn: Sequence[Ned],
    time_limit_s: float = 30.0,
    workers: int = 2,
    seed: int = 0,
    hint: Iterable[Iterable[int]] | Iterable[Iterable[ScheduledTask]] | None = None,
    formulation: str = "intervals",
    greedy: bool = True,
    solver_params: Mapping[str, object] | None = None,
    separation: Separation | None = None,
    exclusive: str = "gated",
    clearance: str = "none",
) -> OptimalResult:
    """Minimise the makespan of the deterministic problem (see the module docstring).

    ``spawn[k-1]`` is where UAV k starts. The durations are ``model``'s, one pick and one
    place per task (``model.fail_prob`` is ignored). ``hint`` (optional) gives per-UAV brick
    orders, or a schedule, e.g. a simulated run's; the solver starts from the best of it and
    of a few greedy list schedules. ``time_limit_s`` bounds the whole call (CP-SAT stops
    there with the best schedule so far, status ``"feasible"``), ``workers`` is CP-SAT's
    thread count, ``seed`` seeds it and the greedy restarts. ``formulation`` is
    ``"intervals"`` (default) or ``"circuit"`` (see the module docstring). ``greedy=False``
    skips the greedy schedules: CP-SAT then starts from the hint, or from UAV 1 doing every
    brick (to test the model itself). ``solver_params`` sets further CP-SAT parameters by
    name, e.g. ``{"log_search_progress": True}``.

    ``separation`` (default ``None``: the model above, unchanged) keeps the UAVs' protected
    volumes apart at the wall: two bricks whose slot approach points are closer than
    ``separation.horizontal_m`` horizontally and ``separation.height_m`` vertically
    *conflict*, and their exclusive stretches may not overlap in time: with ``exclusive=
    "gated"`` (default) the whole gated part, the flight from the safe point to the approach
    point and the place; with ``"place"`` the place only. One ``NoOverlap`` per maximal
    clique of the conflict graph (:func:`~skymason.planner.bounds.conflict_cliques`; pairs
    if the cliques are too many), and each clique's sum, between its earliest start and its
    shortest tail, is a bound. ``clearance`` (:data:`CLEARANCES`) keeps two exclusive
    stretches at conflicting slots apart in time, whichever comes first: ``"least"`` by
    :func:`transition_s` (one pairwise disjunction per conflicting pair), ``"full"`` by the
    flight across a whole separation distance (the cliques' intervals lengthened by it).
    The pick pads need nothing: a deconflicted mission gives each
    UAV its own (:func:`~skymason.planner.airspace.stock_pads`, 3.5 m apart), and the
    flights between stock and wall are not constrained either (the model's UAVs all fetch
    from the stock hover point, with the same durations as without a separation).

    Raises :class:`SolverUnavailableError` without OR-Tools, :class:`ScheduleError` on a
    bad hint, ``ValueError`` on bad arguments.
    """
    if n_uavs < 1:
        raise ValueError("n_uavs must be >= 1")
    if len(spawn) != n_uavs:
        raise ValueError(f"need one spawn point per UAV: {n_uavs} UAVs, {len(spawn)} points")
    if formulation not in FORMULATIONS:
        raise ValueError(f"unknown formulation {formulation!r}: one of {', '.join(FORMULATIONS)}")
    if not (time_limit_s > 0 and workers >= 1):
        raise ValueError("time_limit_s must be positive and workers >= 1")
    _check_exclusive(exclusive, clearance)
    cp_model = _import_cp_model()
    real, whole = _legs(graph, model, spawn, exclusive == "place", separation, clearance)
    bricks = _topological(graph)
    rank = {b: i for i, b in enumerate(bricks)}
    groups = _identical_groups(whole)
    all_used = _all_used_dominates(whole, len(bricks))
    cliques = conflict_cliques(graph, separation, model.approach_m) if separation is not None else ()

    # starting point: the best (in float seconds) of the greedy schedules and the hint
    cands: list[_Candidate]
    if greedy:
        cands = _heuristic_orders(graph, real, seed)
    else:
        cands = [([bricks] + [[] for _ in range(n_uavs - 1)], None)]
    if hint is not None:
        cands.insert(0, (_normalise_orders(graph, n_uavs, hint), None))
    best_orders: list[list[int]] = []
    best_order: dict[int, int] | None = None  # the order of the conflicting gated parts
    best_real = math.inf
    for cand, order in cands:
        timing = _earliest(graph, real, cand, order)
        v = _makespan(timing)
        if v < best_real:
            best_orders, best_real, best_order = cand, v, (_rank(timing) if real.gap else None)
    # ...and in the form the model keeps: every UAV used, identical UAVs in canonical order
    start_orders = _canonical(_fill_every_uav(best_orders) if all_used else best_orders, groups, rank)
    start = _earliest(graph, whole, start_orders, best_order)
    ub = int(_makespan(start))
    v = _makespan(_earliest(graph, real, start_orders, best_order))
    if v < best_real:
        best_orders, best_real = start_orders, v

    head, tail = _heads(graph, whole), _tails(graph, whole)
    loads = _count_loads(whole, head, tail)
    # the critical chain, the counts and the cliques: true bounds, whatever the solver does
    lb_cp = max(int(max(head[b] + tail[b] for b in bricks)), _count_bound(loads, len(bricks)),
                _fleet_bound(whole, head, tail) if all_used else 0, _clique_bound(whole, head, tail, cliques))
    if lb_cp >= ub:  # the starting schedule is optimal already
        return _result(graph, real, best_orders, best_real, lb_cp, "optimal", 0.0, best_real, formulation,
                       best_order, separation=separation, exclusive=exclusive,
                       clearance=clearance, cliques=len(cliques))

    m = cp_model.CpModel()
    n = n_uavs
    owner = {b: u for u, seq in enumerate(start_orders) for b in seq}
    mk = m.NewIntVar(lb_cp, ub, "makespan")
    m.AddHint(mk, ub)
    x = {(u, b): m.NewBoolVar(f"x{u}_{b}") for u in range(n) for b in bricks}
    g = {b: m.NewIntVar(int(head[b]), int(ub - tail[b]), f"g{b}") for b in bricks}  # gated part starts
    for b in bricks:
        m.AddExactlyOne(x[u, b] for u in range(n))
        m.Add(mk >= g[b] + int(tail[b]))
        for d in graph.deps[b]:
            m.Add(g[b] >= g[d] + int(whole.gated[d]))
        m.AddHint(g[b], int(start[b][3]))
        for u in range(n):
            m.AddHint(x[u, b], owner[b] == u)
    work = {b: int(whole.inbound[b] + whole.gated[b] + whole.back[b]) for b in bricks}

    if formulation == "intervals":
        # a task occupies its UAV from its arrival at the hover (h) to its return there
        lo = min(whole.spawn)
        busy = []
        for b in bricks:
            h = m.NewIntVar(lo, int(ub - tail[b] - whole.inbound[b]), f"h{b}")
            m.AddHint(h, int(start[b][2]))
            m.Add(g[b] >= h + int(whole.inbound[b]))
            size = m.NewIntVar(work[b], ub + max(whole.back.values()), f"size{b}")
            end = g[b] + int(whole.gated[b] + whole.back[b])
            m.AddHint(size, int(start[b][4] + whole.back[b] - start[b][2]))
            busy.append(m.NewIntervalVar(h, size, end, f"busy{b}"))
            for u in range(n):
                if whole.spawn[u] > lo:
                    m.Add(h >= int(whole.spawn[u])).OnlyEnforceIf(x[u, b])
        for u in range(n):
            m.AddNoOverlap([m.NewOptionalIntervalVar(iv.StartExpr(), iv.SizeExpr(), iv.EndExpr(), x[u, b], f"on{u}_{b}")
                            for iv, b in zip(busy, bricks)])
        m.AddCumulative(busy, [1] * len(busy), n)  # redundant: the fleet's workload
    else:
        # one circuit per UAV through a depot (node 0, its spawn) and its bricks
        for u, seq in enumerate(start_orders):
            used_arcs = {(0, seq[0]), (seq[-1], 0)} if seq else {(0, 0)}
            used_arcs |= set(zip(seq, seq[1:]))
            node = {b: i for i, b in enumerate(bricks, start=1)}
            empty = m.NewBoolVar(f"empty{u}")
            m.AddHint(empty, not seq)
            arcs = [(0, 0, empty)]
            for b in bricks:
                m.AddImplication(empty, x[u, b].Not())
                arcs.append((node[b], node[b], x[u, b].Not()))
                first, last = m.NewBoolVar(f"first{u}_{b}"), m.NewBoolVar(f"last{u}_{b}")
                m.Add(g[b] >= int(whole.spawn[u] + whole.inbound[b])).OnlyEnforceIf(first)
                arcs += [(0, node[b], first), (node[b], 0, last)]
                m.AddHint(first, (0, b) in used_arcs)
                m.AddHint(last, (b, 0) in used_arcs)
                for c in bricks:
                    if c != b:
                        lit = m.NewBoolVar(f"arc{u}_{b}_{c}")
                        setup = int(whole.back[b] + whole.inbound[c])  # the flight back, pick, flight out
                        m.Add(g[c] >= g[b] + int(whole.gated[b]) + setup).OnlyEnforceIf(lit)
                        arcs.append((node[b], node[c], lit))
                        m.AddHint(lit, (b, c) in used_arcs)
            m.AddCircuit(arcs)

    # redundant, for the LP: UAV u is busy with each of its bricks for inbound + gated + back
    # in a row, from no sooner than its spawn flight and than its first brick's head allows;
    # its last brick needs no flight back but is followed by its tail. For any first brick f
    # and last brick l of u (z and y pick them, the loosest way),
    #   makespan >= max(spawn_u, head_f - inbound_f) + sum of work - back_l + tail_l - gated_l
    for u in range(n):
        used = 1 if all_used else m.NewBoolVar(f"used{u}")
        mine = [b for b in bricks if owner[b] == u]
        f = min(mine, key=lambda b: max(whole.spawn[u], head[b] - whole.inbound[b]), default=None)
        l = max(mine, key=lambda b: whole.back[b] + whole.gated[b] - tail[b], default=None)
        if not all_used:
            m.AddHint(used, bool(mine))
        z = {b: m.NewBoolVar(f"z{u}_{b}") for b in bricks}
        y = {b: m.NewBoolVar(f"y{u}_{b}") for b in bricks}
        for b in bricks:
            if not all_used:
                m.AddImplication(x[u, b], used)
            # z, y => x[u, b], written so that the LP keeps them (two-literal implications
            # would become clauses, which the default linearization leaves out)
            others = [x[v, b] for v in range(n) if v != u]
            m.Add(z[b] + sum(others) <= 1)
            m.Add(y[b] + sum(others) <= 1)
            m.AddHint(z[b], b == f)
            m.AddHint(y[b], b == l)
        m.Add(sum(z.values()) == used)
        k = m.NewIntVar(0, len(bricks), f"count{u}")  # how many bricks u does
        m.Add(k == sum(x[u, b] for b in bricks))
        m.AddHint(k, len(mine))
        least = m.NewIntVar(0, max(loads[u]), f"least{u}")
        m.AddElement(k, loads[u], least)
        m.AddHint(least, loads[u][len(mine)])
        m.Add(mk >= least)
        m.Add(sum(y.values()) == used)
        m.Add(mk >= sum(int(max(whole.spawn[u], head[b] - whole.inbound[b])) * z[b] for b in bricks)
              + sum(work[b] * x[u, b] for b in bricks)
              - sum(int(whole.back[b] + whole.gated[b] - tail[b]) * y[b] for b in bricks))

    # separation: the exclusive stretches at conflicting slots, one at a time per clique
    if cliques:
        clear = math.floor(separation.horizontal_m / model.cruise_speed_m_s * _MS) if separation and clearance == "full" else 0
        excl = {b: m.NewFixedSizeIntervalVar(g[b] + int(whole.offset[b]), int(whole.gated[b] - whole.offset[b]) + clear,
                                             f"excl{b}")
                for b in bricks if whole.gated[b] > whole.offset[b]}
        for clique in cliques:
            ivs = [excl[b] for b in clique if b in excl]
            if len(ivs) >= 2:
                m.AddNoOverlap(ivs)
        if clearance == "least":  # and a transition between two of them, whichever goes first
            for a, gaps in whole.gap.items():
                for b, t in gaps.items():
                    if a < b and t > 0:
                        first = m.NewBoolVar(f"before{a}_{b}")
                        m.AddHint(first, start[a][3] < start[b][3])
                        m.Add(g[b] + int(whole.offset[b]) >= g[a] + int(whole.gated[a] + t)).OnlyEnforceIf(first)
                        m.Add(g[a] + int(whole.offset[a]) >= g[b] + int(whole.gated[b] + t)).OnlyEnforceIf(first.Not())

    # identical UAVs: the one with the lower index has the lower-ranked first brick
    for grp in groups:
        seen: dict[tuple[int, int], object] = {}
        for u in grp:
            prev = None
            for r, b in enumerate(bricks):
                p = m.NewBoolVar(f"seen{u}_{r}")  # u has a brick of rank <= r
                if prev is None:
                    m.Add(p == x[u, b])
                else:
                    m.AddBoolOr([prev, x[u, b]]).OnlyEnforceIf(p)
                    m.AddImplication(prev, p)
                m.AddImplication(x[u, b], p)
                m.AddHint(p, any(rank[c] <= r for c in start_orders[u]))
                seen[u, r] = prev = p
        for a, u in zip(grp, grp[1:]):
            m.Add(x[u, bricks[0]] == 0)
            for r, b in enumerate(bricks[1:], start=1):
                m.AddImplication(x[u, b], seen[a, r - 1])
    m.Minimize(mk)

    solver = cp_model.CpSolver()
    solver.parameters.max_time_in_seconds = max(0.01, time_limit_s)
    solver.parameters.num_workers = workers
    solver.parameters.random_seed = seed
    for param, setting in (solver_params or {}).items():  # e.g. {"linearization_level": 2}
        setattr(solver.parameters, param, setting)
    code = solver.Solve(m)
    if code in (cp_model.INFEASIBLE, cp_model.MODEL_INVALID):  # a bug: the hint is a solution
        raise RuntimeError(f"CP-SAT says the schedule model is {solver.StatusName(code)}")
    lb = max(lb_cp, math.ceil(solver.BestObjectiveBound() - 1e-6))
    orders, value, order = best_orders, best_real, best_order
    if code in (cp_model.OPTIMAL, cp_model.FEASIBLE):
        when = {b: (solver.Value(g[b]), rank[b]) for b in bricks}
        found = [sorted((b for b in bricks if solver.BooleanValue(x[u, b])), key=lambda b: when[b]) for u in range(n)]
        found_order = {b: i for i, b in enumerate(sorted(bricks, key=lambda b: when[b]))} if real.gap else None
        fv = _makespan(_earliest(graph, real, found, found_order))
        if fv <= best_real:
            orders, value, order = found, fv, found_order
    status = "optimal" if code == cp_model.OPTIMAL else "feasible"
    return _result(graph, real, orders, value, lb, status, solver.WallTime(), best_real, formulation, order,
                   separation=separation, exclusive=exclusive, clearance=clearance, cliques=len(cliques))


def _clique_bound(whole: _Legs[int], head: Mapping[int, int], tail: Mapping[int, int],
                  cliques: Iterable[Sequence[int]]) -> int:
    """A clique's exclusive stretches one after the other, from the earliest any of them can
    start to the shortest rest of a chain after one of them ends, each but the first after
    the least transition into it from another (integer ms)."""
    best = 0
    for c in cliques:
        cs = [b for b in c if whole.gated[b] > whole.offset[b]]
        if len(cs) >= 2:
            into = [min(whole.gap[a][b] for a in cs if a != b) for b in cs]
            best = max(best, min(head[b] + whole.offset[b] for b in cs) + sum(whole.gated[b] - whole.offset[b] for b in cs)
                       + sum(into) - max(into) + min(tail[b] - whole.gated[b] for b in cs))
    return best


def _result(graph: AssemblyGraph, real: _Legs[float], orders: Sequence[Sequence[int]], makespan: float, lb_ms: int,
            status: str, solve_s: float, heuristic: float, formulation: str, order: Mapping[int, int] | None = None, *,
            separation: Separation | None = None, exclusive: str = "gated", clearance: str = "none",
            cliques: int = 0) -> OptimalResult:
    timing = _earliest(graph, real, orders, order)
    # the bound of the integer relaxation; it cannot exceed a feasible makespan but for the
    # last float digit, which min() settles
    bound = min(lb_ms / _MS, makespan)
    return OptimalResult(makespan, bound, status, _as_schedule(orders, timing), solve_s,
                         heuristic, formulation, separation, exclusive, clearance, cliques)

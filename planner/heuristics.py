"""Heuristics that pick one brick among candidates (paper section VI-A), by name.

A heuristic is built for a structure by a factory registered under a name. Built-ins:

``h0``  random choice (uniform, from the planner's seeded generator): the baseline;
``h1``  closest to the middle point of the wall's base (3-D distance, so lower first);
``h2``  closest to the central vertical line through that point (horizontal distance);
``h3``  position and length: horizontal distance to the central line minus the brick
        length, so longer bricks close to the centre come first.
``h4``  skymason's: critical path first (highest level first, a classic list-scheduling
        rule): the brick with the longest chain of bricks waiting on it, then the one with the
        most bricks depending directly on it, then the one closest to the central line. It uses the
        assembly graph rather than the wall's shape, so it carries over to other structures.

Scores are "lower is better"; ties are broken by brick id so choices are deterministic.
Add your own with :func:`register_heuristic`.
"""

from __future__ import annotations

import heapq
import random
from collections.abc import Callable, Iterable, Set as AbstractSet
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from skymason.planner.errors import UnknownHeuristicError
from skymason.planner.structure import Structure

if TYPE_CHECKING:
    from skymason.planner.assembly_graph import AssemblyGraph

__all__ = ["Heuristic", "ScoreHeuristic", "ScoredSet", "choice_set", "RandomHeuristic", "make_heuristic", "register_heuristic",
           "heuristic_names"]


class Heuristic(Protocol):
    """Picks the best of a non-empty collection of candidate brick ids."""

    name: str

    def choose(self, candidates: Iterable[int]) -> int: ...


@dataclass
class ScoreHeuristic:
    """A heuristic given by a static score per brick (lower is better)."""

    name: str
    score: dict[int, float]

    def choose(self, candidates: Iterable[int]) -> int:
        score = self.score
        if type(candidates) is ScoredSet and candidates.score is score:
            return candidates.best()
        return min(candidates, key=lambda b: (score[b], b))


class ScoredSet(set[int]):
    """A set of brick ids that keeps its best element under a static score at hand: a planner
    that holds its candidates (the safe tasks, say) in one gets :meth:`ScoreHeuristic.choose`
    in O(log n) per change instead of a scan of them all (the same brick: lowest ``(score,
    id)``). Additions go through :meth:`add`, :meth:`update` or ``|=``; removals need nothing
    (the heap forgets what left the set lazily)."""

    __slots__ = ("score", "_heap")

    def __init__(self, score: dict[int, float], items: Iterable[int] = ()) -> None:
        super().__init__(items)
        self.score = score
        self._heap = [(score[b], b) for b in self]
        heapq.heapify(self._heap)

    def add(self, b: int) -> None:
        if b not in self:
            set.add(self, b)
            heapq.heappush(self._heap, (self.score[b], b))

    def update(self, *others: Iterable[int]) -> None:
        for o in others:
            for b in o:
                self.add(b)

    def __ior__(self, other: AbstractSet[int]) -> ScoredSet:  # type: ignore[override,misc]
        self.update(other)
        return self

    def best(self) -> int:
        """The element of lowest ``(score, id)`` (the set must not be empty)."""
        heap = self._heap
        while heap[0][1] not in self:
            heapq.heappop(heap)
        if len(heap) > 4 * len(self) + 64:  # mostly forgotten entries: start again
            self._heap = heap = [(self.score[b], b) for b in self]
            heapq.heapify(heap)
        return heap[0][1]


def choice_set(heuristic: Heuristic, items: Iterable[int] = ()) -> set[int]:
    """A set for candidates that ``heuristic`` will choose from: a :class:`ScoredSet` for a
    score heuristic, a plain set otherwise."""
    score = getattr(heuristic, "score", None)
    if isinstance(heuristic, ScoreHeuristic) and isinstance(score, dict):
        return ScoredSet(score, items)
    return set(items)


@dataclass
class RandomHeuristic:
    """h0: a uniformly random candidate, from a seeded generator."""

    name: str
    rng: random.Random

    def choose(self, candidates: Iterable[int]) -> int:
        c = sorted(candidates)
        return c[self.rng.randrange(len(c))]


HeuristicFactory = Callable[..., Heuristic]
_REGISTRY: dict[str, HeuristicFactory] = {}


def register_heuristic(name: str, factory: HeuristicFactory) -> None:
    """Register ``factory(structure, rng, graph) -> Heuristic`` under ``name`` (``graph`` is
    the structure's :class:`~skymason.planner.assembly_graph.AssemblyGraph`, or ``None``)."""
    _REGISTRY[name] = factory


def heuristic_names() -> list[str]:
    return sorted(_REGISTRY)


def make_heuristic(name: str, structure: Structure, rng: random.Random | None = None,
                   graph: AssemblyGraph | None = None) -> Heuristic:
    """The heuristic registered as ``name`` for ``structure``.

    >>> from skymason.planner.library import icuas2020
    >>> w = icuas2020()
    >>> h3 = make_heuristic("h3", w)
    >>> w.brick(h3.choose(b.id for b in w.bricks if b.layer == 1)).type.name
    'BLUE'
    """
    try:
        factory = _REGISTRY[name]
    except KeyError:
        raise UnknownHeuristicError(f"unknown heuristic {name!r}; choose one of {', '.join(heuristic_names())}") from None
    if graph is not None and graph.structure is structure and _STATIC.get(name) is factory:
        # a static score per brick (no generator): built once per graph, shared by every agent and mission
        return graph.derived(("heuristic", name), lambda: factory(structure, random.Random(0), graph))
    return factory(structure, rng or random.Random(0), graph)


def _h1(s: Structure, rng: random.Random, graph: AssemblyGraph | None = None) -> Heuristic:
    m = s.base_middle
    return ScoreHeuristic("h1", {b.id: b.pose.position.distance_to(m) for b in s.bricks})


def _h2(s: Structure, rng: random.Random, graph: AssemblyGraph | None = None) -> Heuristic:
    m = s.base_middle
    return ScoreHeuristic("h2", {b.id: b.pose.position.horizontal_distance_to(m) for b in s.bricks})


def _h3(s: Structure, rng: random.Random, graph: AssemblyGraph | None = None) -> Heuristic:
    m = s.base_middle
    return ScoreHeuristic("h3", {b.id: b.pose.position.horizontal_distance_to(m) - b.length_m for b in s.bricks})


def _h4(s: Structure, rng: random.Random, graph: AssemblyGraph | None = None) -> Heuristic:
    from skymason.planner.assembly_graph import AssemblyGraph

    g = graph or AssemblyGraph(s)
    level: dict[int, int] = {}  # bricks on the longest chain of dependents, b included
    below: dict[int, int] = {}
    for b in reversed(g.order):  # every dependent before what it depends on
        level[b] = 1 + max((level[d] for d in g.dependents[b]), default=0)
    n = len(s.bricks) + 1
    for b in g.deps:
        below[b] = len(g.dependents[b])
    m = s.base_middle
    width = max((b.pose.position.horizontal_distance_to(m) for b in s.bricks), default=0.0) + 1.0
    return ScoreHeuristic("h4", {
        b.id: -(level[b.id] * n + below[b.id]) + b.pose.position.horizontal_distance_to(m) / width for b in s.bricks
    })


register_heuristic("h0", lambda s, rng, graph=None: RandomHeuristic("h0", rng))
register_heuristic("h1", _h1)
register_heuristic("h2", _h2)
register_heuristic("h3", _h3)
register_heuristic("h4", _h4)

_STATIC: dict[str, HeuristicFactory] = {name: _REGISTRY[name] for name in ("h1", "h2", "h3", "h4")}
"""The built-in heuristics that use no generator: a graph keeps the one it was given (a
name registered again with another factory is built anew each time)."""

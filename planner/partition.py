"""Offline task allocation of the communication-less strategy (paper section V-A, eq. 7-10).

The bricks ``V`` of a structure are split among ``n`` UAVs, numbered ``1..n`` like their
MAVLink system ids, into sets ``A_1..A_n`` with ``V = A_1 ∪ ... ∪ A_n`` (eq. 7, and the sets
are disjoint). A good allocation

* has few **inter-dependencies**, measured by eq. 10::

      sum_i |conn_G(A_i) ∩ (V − A_i)|

  where ``conn_G(A)`` (eq. 9) is every brick some brick of ``A`` depends on, directly or
  transitively (the descendants of ``A`` in the assembly graph, whose edge ``(u, v)`` means
  *u depends on v*); and
* **shares the work evenly**, by *expected task time* (the sum of
  :meth:`~skymason.planner.durations.DurationModel.task_s` of the bricks of a UAV, seconds), not only
  by brick count.

Methods (:func:`partition_methods`, chosen by name in :func:`make_partition`):

``metis`` (the default)
    Several initial partitions — METIS (:mod:`pymetis`) k-way partitions of the undirected
    assembly graph with vertex weights = expected task time and a few edge weightings,
    whole weakly connected components (segments) packed into UAVs, vertical strips, and
    Louvain communities packed into ``n`` parts — each improved by a local search that
    moves boundary bricks between UAVs while it lowers eq. 10 and keeps every UAV's load
    under ``cap = max((1 + eps) * mean load, LPT bound)``. The best by eq. 10 (then by
    balance) wins. This is Fig. 7 case C.
``sparse``
    Fig. 7 case A: bricks dealt round-robin to UAVs 1, 2, ..., n in placement order (many
    direct inter-dependencies).
``layered``
    Fig. 7 case B: bands of layers, bottom band to UAV 1, cut by expected time, so
    ``conn_G(A_3) ⊇ A_2 ∪ A_1`` (many indirect inter-dependencies). The paper's case B also
    has few *direct* ones; on short walls where a band is a single layer (icuas2020 with 3
    UAVs) every support edge crosses bands, so ours has many direct ones too.
``columns``
    A geometric baseline: vertical strips along the wall (segment by segment, ordered along
    each segment), cut by expected time.

Everything here is pure: no I/O, no clock, no global random state. Randomness comes from
the ``seed`` argument only, and the local search is bounded by pass and work counts (not by
time), so the same inputs always give the same partition. The work allowed grows linearly
with the number of bricks. A caller that needs an answer by a deadline also passes
``time_budget_s`` and the ``clock`` to measure it with (the planner has no clock of its
own): the search then stops at the budget with the best partition found so far, which is
still complete and balanced, but may then depend on the machine's speed.

Graphs: the functions take an :class:`~skymason.planner.assembly_graph.AssemblyGraph` or a bare
``networkx.DiGraph`` over brick ids (same edge convention). With a bare graph there is no
structure to compute task times from: a brick weighs its ``task_s`` node attribute if it
has one, else 1 (loads are then brick counts).

>>> from skymason.planner.library import icuas2020
>>> from skymason.planner.assembly_graph import AssemblyGraph
>>> from skymason.planner.durations import DurationModel
>>> g, m = AssemblyGraph(icuas2020()), DurationModel()
>>> p = make_partition("metis", g, m, 3, seed=0)
>>> sorted(p.assignment) == sorted(g.graph.nodes), set(p.assignment.values()) <= {1, 2, 3}
(True, True)
>>> r = interdependencies(g, p, m)
>>> r.eq10 < interdependencies(g, make_partition("layered", g, m, 3), m).eq10
True
"""

from __future__ import annotations

import heapq
import random
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

import networkx as nx

from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.durations import DurationModel
from skymason.planner.errors import SkymasonError
from skymason.planner.structure import Structure

__all__ = [
    "DEFAULT_METHOD",
    "DEFAULT_EPS",
    "Partition",
    "PartitionError",
    "InterdependencyReport",
    "conn_of_set",
    "eq10",
    "eq10_terms",
    "direct_interdependencies",
    "indirect_interdependencies",
    "interdependencies",
    "make_partition",
    "partition_methods",
]

DEFAULT_METHOD = "metis"
"""The recommended method name for :func:`make_partition` (Fig. 7 case C)."""
DEFAULT_EPS = 0.15
"""Default balance tolerance: every UAV's expected load stays <= (1 + eps) * mean load."""

GraphLike = AssemblyGraph | nx.DiGraph


class PartitionError(SkymasonError, ValueError):
    """A task allocation was asked for something impossible or unknown (bad method name,
    ``n < 1``, an assignment that misses bricks or names UAVs outside ``1..n``)."""


# --------------------------------------------------------------------------------------------
# the partition
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Partition:
    """An allocation of bricks to UAVs ``1..n``.

    ``assignment`` maps every brick id to its UAV (read-only), ``n`` is the number of UAVs
    (some may own nothing when there are more UAVs than bricks), ``method`` the name of the
    method that made it.

    >>> p = Partition({1: 1, 2: 2, 3: 1}, n=3, method="hand")
    >>> sorted(p.bricks_of(1)), sorted(p.bricks_of(3))
    ([1, 3], [])
    """

    assignment: Mapping[int, int]
    n: int
    method: str = "given"
    _parts: dict[int, frozenset[int]] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.n, int) or self.n < 1:
            raise PartitionError(f"a partition needs n >= 1 UAVs, got {self.n!r}")
        a = dict(self.assignment)
        bad = sorted({u for u in a.values() if not (isinstance(u, int) and 1 <= u <= self.n)}, key=str)
        if bad:
            raise PartitionError(f"UAV ids must be in 1..{self.n}, got {bad}")
        object.__setattr__(self, "assignment", MappingProxyType(a))
        parts: dict[int, set[int]] = {u: set() for u in range(1, self.n + 1)}
        for b, u in a.items():
            parts[u].add(b)
        self._parts.update({u: frozenset(s) for u, s in parts.items()})

    def __hash__(self) -> int:
        return hash((frozenset(self.assignment.items()), self.n, self.method))

    @property
    def uavs(self) -> range:
        """The UAV ids ``1..n``."""
        return range(1, self.n + 1)

    def bricks_of(self, uav: int) -> frozenset[int]:
        """A_uav: the bricks initially assigned to ``uav`` (empty for an unknown UAV id)."""
        return self._parts.get(uav, frozenset())

    def parts(self) -> dict[int, frozenset[int]]:
        """``{uav: A_uav}`` for every UAV ``1..n``."""
        return dict(self._parts)

    def owner(self, brick: int) -> int:
        """The UAV brick ``brick`` is assigned to (KeyError if unknown)."""
        return self.assignment[brick]

    def loads_s(self, structure: Structure, model: DurationModel) -> dict[int, float]:
        """Expected work of each UAV: the sum of ``model.task_s`` of its bricks, seconds."""
        out = {u: 0.0 for u in self.uavs}
        for b, u in self.assignment.items():
            out[u] += model.task_s(structure, structure.brick(b))
        return out

    def check_complete(self, bricks: Iterable[int]) -> None:
        """Raise :class:`PartitionError` unless every brick of ``bricks`` is assigned and
        nothing else is (eq. 7 with disjoint sets)."""
        want = set(bricks)
        have = set(self.assignment)
        missing, extra = sorted(want - have), sorted(have - want)
        if missing or extra:
            raise PartitionError(
                f"partition is not complete: {len(missing)} unassigned brick(s) {missing[:10]}, "
                f"{len(extra)} unknown brick(s) {extra[:10]}"
            )


# --------------------------------------------------------------------------------------------
# counting inter-dependencies
# --------------------------------------------------------------------------------------------
def _digraph(graph: GraphLike) -> nx.DiGraph:
    return graph.graph if isinstance(graph, AssemblyGraph) else graph


def _assignment(partition: Partition | Mapping[int, int]) -> Mapping[int, int]:
    return partition.assignment if isinstance(partition, Partition) else partition


def _check_covers(g: nx.DiGraph, a: Mapping[int, int]) -> None:
    missing = [b for b in g if b not in a]
    if missing:
        raise PartitionError(f"{len(missing)} brick(s) have no UAV, e.g. {sorted(missing)[:10]}")


def conn_of_set(graph: GraphLike, bricks: Iterable[int]) -> set[int]:
    """conn_G(A) (eq. 9): every brick reachable from a brick of ``bricks``, by one
    multi-source depth-first search (O(V + E), not one search per brick).

    Bricks of ``A`` are in the result only if another brick of ``A`` depends on them.

    >>> g = nx.DiGraph([(3, 2), (2, 1), (4, 1)])
    >>> sorted(conn_of_set(g, {3, 4}))
    [1, 2]
    """
    g = _digraph(graph)
    seen: set[int] = set()
    stack = [v for u in bricks for v in g.successors(u)]
    succ = g._succ  # adjacency dict; iterating it avoids per-call view objects
    while stack:
        v = stack.pop()
        if v in seen:
            continue
        seen.add(v)
        stack.extend(w for w in succ[v] if w not in seen)
    return seen


def eq10_terms(graph: GraphLike, partition: Partition | Mapping[int, int], n: int | None = None) -> dict[int, int]:
    """The terms of eq. 10 per UAV: ``{i: |conn_G(A_i) ∩ (V − A_i)|}``.

    ``partition`` is a :class:`Partition` or a mapping brick -> UAV; UAVs ``1..n`` appear
    (``n`` defaults to the partition's, or to the largest UAV id of the mapping).

    >>> g = nx.DiGraph([(3, 2), (2, 1)])   # 3 on 2 on 1
    >>> eq10_terms(g, {1: 1, 2: 1, 3: 2})   # UAV 2 waits for 2 and (through it) 1
    {1: 0, 2: 2}
    """
    g = _digraph(graph)
    a = _assignment(partition)
    _check_covers(g, a)
    if n is None:
        n = partition.n if isinstance(partition, Partition) else max(a.values(), default=0)
    parts: dict[int, list[int]] = {u: [] for u in range(1, n + 1)}
    for b in g:
        parts.setdefault(a[b], []).append(b)
    out = {}
    for u, members in parts.items():
        c = conn_of_set(g, members)
        out[u] = sum(1 for v in c if a[v] != u)
    return out


def eq10(graph: GraphLike, partition: Partition | Mapping[int, int]) -> int:
    """Eq. 10: ``sum_i |conn_G(A_i) ∩ (V − A_i)|``, the number of (UAV, brick of another
    UAV it depends on, directly or not) pairs. O(n (V + E)).

    >>> g = nx.DiGraph([(3, 2), (2, 1)])
    >>> eq10(g, {1: 1, 2: 2, 3: 3})   # UAV 2 needs brick 1, UAV 3 needs 2 and 1
    3
    """
    return sum(eq10_terms(graph, partition).values())


def direct_interdependencies(graph: GraphLike, partition: Partition | Mapping[int, int]) -> int:
    """Direct inter-dependencies: the number of arcs ``(u, v)`` of G (u depends on v) whose
    ends belong to different UAVs.

    >>> direct_interdependencies(nx.DiGraph([(3, 2), (2, 1)]), {1: 1, 2: 1, 3: 2})
    1
    """
    g = _digraph(graph)
    a = _assignment(partition)
    _check_covers(g, a)
    return sum(1 for u, v in g.edges if a[u] != a[v])


def indirect_interdependencies(graph: GraphLike, partition: Partition | Mapping[int, int]) -> int:
    """Indirect inter-dependencies: the number of ordered pairs ``(u, v)`` with
    ``v ∈ conn_G(u)``, u and v owned by different UAVs, and ``(u, v)`` *not* an arc of G
    (so v is reached from u only by paths of length > 1).

    ``direct + indirect`` is then the number of pairs of bricks of different UAVs where
    one depends on the other at all. Computed with one reachability bitset per brick,
    per weakly connected component (memory ~ sum of component size² / 8 bytes).

    >>> g = nx.DiGraph([(3, 2), (2, 1), (3, 1)])   # 3 -> 1 is both an arc and a 2-path
    >>> indirect_interdependencies(g, {1: 1, 2: 2, 3: 2})   # (2,1) and (3,1) are arcs
    0
    >>> indirect_interdependencies(nx.DiGraph([(3, 2), (2, 1)]), {1: 1, 2: 2, 3: 2})
    1
    """
    g = _digraph(graph)
    a = _assignment(partition)
    _check_covers(g, a)
    total = 0
    for comp in nx.weakly_connected_components(g):
        sub = g.subgraph(comp)
        order = list(nx.topological_sort(sub))  # u before v for every arc u -> v
        pos = {b: i for i, b in enumerate(order)}
        desc: dict[int, int] = {}
        owner_mask: dict[int, int] = {}
        for b in order:
            owner_mask[a[b]] = owner_mask.get(a[b], 0) | (1 << pos[b])
        for b in reversed(order):
            m = 0
            for w in g._succ[b]:
                m |= desc[w] | (1 << pos[w])
            desc[b] = m
        for b in order:
            foreign = desc[b] & ~owner_mask[a[b]]
            if not foreign:
                continue
            arcs = sum(1 for w in g._succ[b] if a[w] != a[b])
            total += foreign.bit_count() - arcs
    return total


@dataclass(frozen=True)
class InterdependencyReport:
    """How good an allocation is (paper section V-A).

    ``eq10`` is eq. 10 and ``eq10_terms[i]`` its term for UAV i; ``direct`` the number of
    arcs between bricks of different UAVs; ``indirect`` the number of ordered pairs
    ``(u, v)`` of bricks of different UAVs with ``v ∈ conn_G(u)`` that are not arcs (see
    :func:`indirect_interdependencies`); ``loads_s[i]`` the expected work of UAV i (seconds,
    or brick weights for a bare graph); ``imbalance`` = max load / mean load over the ``n``
    UAVs (1.0 = perfectly even; 1.0 too when there is no work at all).
    """

    eq10: int
    direct: int
    indirect: int
    eq10_terms: Mapping[int, int]
    loads_s: Mapping[int, float]
    imbalance: float

    def summary(self) -> str:
        """One line: ``eq10=.. direct=.. indirect=.. imbalance=..``."""
        return f"eq10={self.eq10} direct={self.direct} indirect={self.indirect} imbalance={self.imbalance:.3f}"


def interdependencies(
    graph: GraphLike, partition: Partition | Mapping[int, int], model: DurationModel | None = None,
    *, n: int | None = None,
) -> InterdependencyReport:
    """Eq. 10, direct and indirect inter-dependencies and load balance of ``partition``.

    With an :class:`AssemblyGraph`, loads are expected task times under ``model`` (default
    :class:`DurationModel()`); with a bare DiGraph, the ``task_s`` node attribute or 1.

    >>> g = nx.DiGraph([(3, 2), (2, 1)])
    >>> interdependencies(g, {1: 1, 2: 1, 3: 2}).summary()
    'eq10=2 direct=1 indirect=1 imbalance=1.333'
    """
    g = _digraph(graph)
    a = _assignment(partition)
    if n is None:
        n = partition.n if isinstance(partition, Partition) else max(a.values(), default=1)
    terms = eq10_terms(g, a, n)
    w = _weights(graph, model)
    loads = {u: 0.0 for u in range(1, n + 1)}
    for b in g:
        loads[a[b]] = loads.get(a[b], 0.0) + w[b]
    total = sum(loads.values())
    imbalance = max(loads.values()) / (total / n) if total > 0 else 1.0
    return InterdependencyReport(
        eq10=sum(terms.values()),
        direct=direct_interdependencies(g, a),
        indirect=indirect_interdependencies(g, a),
        eq10_terms=MappingProxyType(terms),
        loads_s=MappingProxyType(loads),
        imbalance=imbalance,
    )


def _weights(graph: GraphLike, model: DurationModel | None) -> dict[int, float]:
    """Expected task time of every brick, seconds (bare graphs: ``task_s`` attribute or 1)."""
    if isinstance(graph, AssemblyGraph):
        m = model or DurationModel()
        s = graph.structure
        return {b: m.task_s(s, s.brick(b)) for b in graph.graph}
    return {b: float(d.get("task_s", 1.0)) for b, d in graph.nodes(data=True)}


# --------------------------------------------------------------------------------------------
# internal graph representation and helpers
# --------------------------------------------------------------------------------------------
class _Ctx:
    """Index-based view of the graph: bricks 0..N-1 in id order, adjacency lists, weights."""

    def __init__(self, graph: GraphLike, model: DurationModel | None, n: int, eps: float,
                 clock: Callable[[], float] | None = None, time_budget_s: float | None = None) -> None:
        g = _digraph(graph)
        self.clock = clock
        self.deadline = None if clock is None or time_budget_s is None else clock() + time_budget_s
        self.spent = False
        self.graph = graph
        self.structure: Structure | None = graph.structure if isinstance(graph, AssemblyGraph) else None
        self.ids: list[int] = sorted(g)
        self.index = {b: i for i, b in enumerate(self.ids)}
        ix = self.index
        self.succ: list[list[int]] = [sorted(ix[v] for v in g._succ[b]) for b in self.ids]
        self.pred: list[list[int]] = [sorted(ix[u] for u in g._pred[b]) for b in self.ids]
        self.edges: list[tuple[int, int]] = [(ix[u], ix[v]) for u, v in g.edges]
        self.constraint: list[set[int]] = [set(d.get("constraint", ())) for _, _, d in g.edges(data=True)]
        wmap = _weights(graph, model)
        self.w: list[float] = [wmap[b] for b in self.ids]
        self.N = len(self.ids)
        self.n = n
        self.total = sum(self.w)
        self.mean = self.total / n
        # rank: u before v for every arc u -> v (dependent before dependency), ties by id
        order = list(nx.lexicographical_topological_sort(g))
        self.rank = [0] * self.N
        for r, b in enumerate(order):
            self.rank[ix[b]] = r
        self.by_rank = [ix[b] for b in order]
        self.cap = max((1.0 + eps) * self.mean, _lpt_bound(self.w, n))

    def expired(self) -> bool:
        """True once the caller's time budget is spent (never without one). Once spent, it
        stays spent without reading the clock again."""
        if not self.spent and self.deadline is not None and self.clock is not None:
            self.spent = self.clock() >= self.deadline
        return self.spent

    def to_assignment(self, part: list[int]) -> dict[int, int]:
        return {self.ids[i]: part[i] + 1 for i in range(self.N)}

    def loads(self, part: list[int]) -> list[float]:
        out = [0.0] * self.n
        for i, p in enumerate(part):
            out[p] += self.w[i]
        return out

    def eq10(self, part: list[int]) -> int:
        """sum_p |conn(A_p) - A_p|, by one pass over the bricks, dependents first: the parts
        that own a (transitive) dependent of each brick, as a bit set."""
        pred = self.pred
        above = [0] * self.N
        total = 0
        for v in self.by_rank:
            m = 0
            for u in pred[v]:
                m |= above[u] | (1 << part[u])
            above[v] = m
            if m:
                total += (m & ~(1 << part[v])).bit_count()
        return total

    def conn_sets(self, part: list[int]) -> list[set[int]]:
        members: list[list[int]] = [[] for _ in range(self.n)]
        for i, p in enumerate(part):
            members[p].append(i)
        out = []
        succ = self.succ
        for p in range(self.n):
            seen: set[int] = set()
            stack: list[int] = []
            for u in members[p]:
                for v in succ[u]:
                    if v not in seen:
                        seen.add(v)
                        stack.append(v)
            while stack:
                for v in succ[stack.pop()]:
                    if v not in seen:
                        seen.add(v)
                        stack.append(v)
            out.append(seen)
        return out

    def components(self) -> list[list[int]]:
        """Weakly connected components, each sorted, in order of their smallest brick id."""
        seen = [False] * self.N
        comps = []
        for s in range(self.N):
            if seen[s]:
                continue
            seen[s] = True
            comp, stack = [], [s]
            while stack:
                v = stack.pop()
                comp.append(v)
                for w in self.succ[v] + self.pred[v]:
                    if not seen[w]:
                        seen[w] = True
                        stack.append(w)
            comps.append(sorted(comp))
        return comps


def _count_in(d: set[int], part: list[int], p: int) -> int:
    return sum(1 for v in d if part[v] == p)


def _lpt_bound(w: list[float], n: int) -> float:
    """Max load of a longest-processing-time-first packing of single bricks into n UAVs:
    an achievable max load (<= 4/3 of the optimum), used so the cap is always feasible."""
    loads = [0.0] * n
    heap = [(0.0, p) for p in range(n)]
    for x in sorted(w, reverse=True):
        load, p = heapq.heappop(heap)
        loads[p] = load + x
        heapq.heappush(heap, (loads[p], p))
    return max(loads, default=0.0)


def _slice_by_load(ctx: _Ctx, order: list[int]) -> list[int]:
    """Cut a sequence of bricks into n contiguous runs of about equal expected time: a brick
    goes to run floor((time before it + half its own) / mean)."""
    part = [0] * ctx.N
    acc = 0.0
    for i in order:
        p = int((acc + ctx.w[i] / 2.0) / ctx.mean) if ctx.mean > 0 else 0
        part[i] = min(max(p, 0), ctx.n - 1)
        acc += ctx.w[i]
    return part


def _placement_order(ctx: _Ctx) -> list[int]:
    """A placement order, dependencies first, ties by brick id (as
    :meth:`AssemblyGraph.topological_order`)."""
    g = _digraph(ctx.graph)
    return [ctx.index[b] for b in nx.lexicographical_topological_sort(g.reverse(copy=False))]


def _heights(ctx: _Ctx) -> list[int]:
    """Longest path (in arcs) from each brick down to a brick with no dependency."""
    h = [0] * ctx.N
    for i in sorted(range(ctx.N), key=lambda i: -ctx.rank[i]):  # dependencies first
        if ctx.succ[i]:
            h[i] = 1 + max(h[j] for j in ctx.succ[i])
    return h


# --------------------------------------------------------------------------------------------
# baselines
# --------------------------------------------------------------------------------------------
def _sparse(ctx: _Ctx, seed: int) -> list[int]:
    part = [0] * ctx.N
    for k, i in enumerate(_placement_order(ctx)):
        part[i] = k % ctx.n
    return part


def _layer_key(ctx: _Ctx) -> Callable[[int], tuple]:
    s = ctx.structure
    if s is not None:
        def key(i: int) -> tuple:
            b = s.brick(ctx.ids[i])
            return (b.layer, b.segment, b.start_m, b.id)
        return key
    h = _heights(ctx)
    return lambda i: (h[i], ctx.ids[i])


def _layered(ctx: _Ctx, seed: int) -> list[int]:
    return _slice_by_load(ctx, sorted(range(ctx.N), key=_layer_key(ctx)))


def _column_order(ctx: _Ctx) -> list[int]:
    s = ctx.structure
    if s is None:
        raise PartitionError("method 'columns' needs an AssemblyGraph (brick positions), not a bare graph")

    def key(i: int) -> tuple:
        b = s.brick(ctx.ids[i])
        return (b.segment, round(b.centre_m, 6), b.layer, b.id)

    return sorted(range(ctx.N), key=key)


def _columns(ctx: _Ctx, seed: int) -> list[int]:
    return _slice_by_load(ctx, _column_order(ctx))


# --------------------------------------------------------------------------------------------
# metis + packing + local search
# --------------------------------------------------------------------------------------------
def _metis(ctx: _Ctx, nodes: list[int], k: int, seed: int, eweight: Callable[[int, int, set[int]], int] | None,
           ufactor: int = 30) -> list[int]:
    """pymetis k-way partition of the undirected subgraph on ``nodes``; returns the part of
    each node (0..k-1), aligned with ``nodes``."""
    import pymetis

    if k <= 1 or len(nodes) <= 1:
        return [0] * len(nodes)
    if k >= len(nodes):
        return list(range(len(nodes)))
    local = {v: j for j, v in enumerate(nodes)}
    nbrs: list[dict[int, int]] = [dict() for _ in nodes]
    for (u, v), c in zip(ctx.edges, ctx.constraint):
        if u in local and v in local:
            ew = eweight(u, v, c) if eweight else 1
            a, b = local[u], local[v]
            nbrs[a][b] = nbrs[a].get(b, 0) + ew
            nbrs[b][a] = nbrs[b].get(a, 0) + ew
    xadj, adjncy, ew_list = [0], [], []
    for d in nbrs:
        for b in sorted(d):
            adjncy.append(b)
            ew_list.append(d[b])
        xadj.append(len(adjncy))
    vw = [max(1, int(round(ctx.w[v] * 10))) for v in nodes]  # deciseconds
    opts = pymetis.Options(seed=int(seed) % (2**31 - 1), ufactor=ufactor)
    ew_arg = ew_list if adjncy else None
    csr = getattr(pymetis, "CSRAdjacency", None)  # pymetis >= 2025.2; xadj/adjncy before
    if csr is not None:
        res = pymetis.part_graph(k, adjacency=csr(xadj, adjncy), vweights=vw, eweights=ew_arg, options=opts)
    else:  # pragma: no cover - older pymetis
        res = pymetis.part_graph(k, xadj=xadj, adjncy=adjncy, vweights=vw, eweights=ew_arg, options=opts)
    parts = list(res[1])
    return [int(p) for p in parts]


def _pack(ctx: _Ctx, groups: list[list[int]], seed: int) -> list[int]:
    """Pack groups of bricks into n parts, longest expected time first, each to the least
    loaded part; a group heavier than the mean load is first split by METIS into
    ceil(load / mean) pieces."""
    pieces: list[list[int]] = []
    for g in groups:
        load = sum(ctx.w[i] for i in g)
        k = int(-(-load // ctx.mean)) if ctx.mean > 0 else 1
        if k <= 1:
            pieces.append(g)
            continue
        sub = _metis(ctx, g, min(k, len(g)), seed, None, ufactor=10)
        split: dict[int, list[int]] = {}
        for v, p in zip(g, sub):
            split.setdefault(p, []).append(v)
        pieces.extend(split[p] for p in sorted(split))
    pieces.sort(key=lambda g: (-sum(ctx.w[i] for i in g), g[0]))
    heap = [(0.0, p) for p in range(ctx.n)]
    part = [0] * ctx.N
    for g in pieces:
        load, p = heapq.heappop(heap)
        for i in g:
            part[i] = p
        heapq.heappush(heap, (load + sum(ctx.w[i] for i in g), p))
    return part


class _LocalSearch:
    """Moves boundary bricks between parts while eq. 10 drops (or stays equal and the two
    loads get more even), keeping every load <= cap. Maintains A_p, conn(A_p) and the eq. 10
    terms incrementally; every brick visited while evaluating a move costs one unit of
    ``budget``, so the search is bounded without a clock."""

    def __init__(self, ctx: _Ctx, part: list[int], budget: int) -> None:
        self.ctx = ctx
        self.part = list(part)
        self.A: list[set[int]] = [set() for _ in range(ctx.n)]
        for i, p in enumerate(self.part):
            self.A[p].add(i)
        self.D = ctx.conn_sets(self.part)
        self.T = [len(d) - _count_in(d, self.part, p) for p, d in enumerate(self.D)]
        self.load = ctx.loads(self.part)
        self.budget = budget

    @property
    def value(self) -> int:
        return sum(self.T)

    def exhausted(self) -> bool:
        """No work budget left, or the caller's time budget is spent."""
        return self.budget <= 0 or self.ctx.expired()

    def _removal(self, b: int, p: int) -> tuple[int, list[int]]:
        """(change of T_p, bricks leaving conn(A_p)) if b leaves A_p."""
        D, A = self.D[p], self.A[p]
        if b in D:  # someone else in A_p depends on b: conn unchanged, b now counts
            return 1, []
        ctx = self.ctx
        lost: set[int] = set()
        heap = [(ctx.rank[v], v) for v in ctx.succ[b]]
        heapq.heapify(heap)
        done: set[int] = set()
        while heap:
            _, v = heapq.heappop(heap)
            if v in done:
                continue
            done.add(v)
            self.budget -= 1
            keep = False
            for u in ctx.pred[v]:
                if u != b and (u in A or (u in D and u not in lost)):
                    keep = True
                    break
            if not keep:
                lost.add(v)
                for s in ctx.succ[v]:
                    if s not in done:
                        heapq.heappush(heap, (ctx.rank[s], s))
        return -sum(1 for v in lost if v not in A), list(lost)

    def _addition(self, b: int, q: int, limit: int) -> tuple[int, list[int]] | None:
        """(change of T_q, bricks entering conn(A_q)) if b joins A_q; None as soon as the
        change exceeds ``limit``."""
        D, A = self.D[q], self.A[q]
        succ = self.ctx.succ
        delta = -1 if b in D else 0
        new: list[int] = []
        seen: set[int] = set()
        stack = [v for v in succ[b] if v not in D]
        while stack:
            v = stack.pop()
            if v in seen:
                continue
            seen.add(v)
            new.append(v)
            self.budget -= 1
            if v not in A:
                delta += 1
                if delta > limit:
                    return None
            for s in succ[v]:
                if s not in D and s not in seen:
                    stack.append(s)
        return delta, new

    def try_move(self, b: int, targets: Iterable[int], force: bool = False) -> bool:
        """Apply the best improving move of b to one of ``targets``; True if moved.
        With ``force`` (balance repair), take the least bad move even if eq. 10 rises."""
        ctx = self.ctx
        p = self.part[b]
        wb = ctx.w[b]
        dp, lost = self._removal(b, p)
        best = None
        for q in targets:
            if q == p or self.load[q] + wb > ctx.cap + 1e-9:
                continue
            evens = self.load[q] + wb < self.load[p] - 1e-9
            if force:
                limit = 10**12 if best is None else best[0] - dp
            else:
                limit = -dp if evens else -dp - 1
                if best is not None:
                    limit = min(limit, best[0] - dp - 1)
            r = self._addition(b, q, limit)
            if r is None:
                continue
            dq, new = r
            total = dp + dq
            if best is None or total < best[0]:
                best = (total, q, new)
        if best is None:
            return False
        total, q, new = best
        self.T[p] += dp
        self.T[q] += total - dp
        self.D[p].difference_update(lost)
        self.D[q].update(new)
        self.A[p].discard(b)
        self.A[q].add(b)
        self.part[b] = q
        self.load[p] -= wb
        self.load[q] += wb
        return True

    def _neighbour_parts(self, b: int) -> list[int]:
        """The parts of b's dependencies, and those of its dependents other than b's own."""
        ctx, part = self.ctx, self.part
        out = {part[v] for v in ctx.succ[b]}
        p = part[b]
        for v in ctx.pred[b]:
            if part[v] != p:
                out.add(part[v])
        return sorted(out)

    def _on_boundary(self, b: int) -> bool:
        """``bool(self._neighbour_parts(b))``, without building it."""
        if self.ctx.succ[b]:
            return True
        part = self.part
        p = part[b]
        return any(part[v] != p for v in self.ctx.pred[b])

    def repair(self, rng: random.Random) -> None:
        """Move bricks out of parts over the cap (least eq. 10 damage first)."""
        ctx = self.ctx
        for _ in range(ctx.N):
            over = [p for p in range(ctx.n) if self.load[p] > ctx.cap + 1e-9]
            if not over or self.budget <= 0:
                return
            p = max(over, key=lambda p: self.load[p])
            members = sorted(self.A[p])
            boundary = [b for b in members if self._on_boundary(b)]
            rng.shuffle(boundary)
            moved = False
            for b in boundary[:64]:
                if self.try_move(b, self._neighbour_parts(b), force=True):
                    moved = True
                    break
            if not moved:  # no neighbour can take it: send any brick to the least loaded part
                q = min(range(ctx.n), key=lambda q: self.load[q])
                b = min(members, key=lambda b: ctx.rank[b])
                if not self.try_move(b, [q], force=True):
                    return

    def snapshot(self) -> tuple:
        return (list(self.part), [set(a) for a in self.A], [set(d) for d in self.D], list(self.T), list(self.load))

    def restore(self, snap: tuple) -> None:
        part, A, D, T, load = snap
        self.part, self.A, self.D, self.T, self.load = list(part), [set(a) for a in A], [set(d) for d in D], list(T), list(load)

    def perturb(self, rng: random.Random, size: int) -> None:
        """Force a connected handful of bricks (grown from a random boundary brick inside
        its part) into one neighbouring part, whatever it does to eq. 10."""
        ctx = self.ctx
        boundary = [b for b in range(ctx.N) if self._on_boundary(b)]
        if not boundary:
            return
        b = rng.choice(boundary)
        p = self.part[b]
        q = rng.choice(self._neighbour_parts(b))
        region, frontier = [b], [b]
        seen = {b}
        while frontier and len(region) < size:
            v = frontier.pop(rng.randrange(len(frontier)))
            for w in ctx.succ[v] + ctx.pred[v]:
                if w not in seen and self.part[w] == p:
                    seen.add(w)
                    region.append(w)
                    frontier.append(w)
                    if len(region) >= size:
                        break
        for v in region:
            self.try_move(v, [q], force=True)

    def iterate(self, rng: random.Random, rounds: int, passes: int) -> None:
        """Iterated local search: perturb, descend, keep the result if eq. 10 (then the
        largest load) is no worse, else go back to the best partition found."""
        self.run(rng, passes)
        best = self.snapshot()
        best_score = (self.value, max(self.load))
        for _ in range(rounds):
            if self.exhausted():
                break
            self.perturb(rng, rng.randint(1, max(2, min(12, self.ctx.N // 8))))
            self.run(rng, passes)
            score = (self.value, max(self.load))
            if max(self.load) <= self.ctx.cap + 1e-9 and score <= best_score:
                best, best_score = self.snapshot(), score
            else:
                self.restore(best)
        self.restore(best)

    def run(self, rng: random.Random, passes: int) -> None:
        ctx = self.ctx
        for _ in range(passes):
            order = [b for b in range(ctx.N) if self._on_boundary(b)]
            rng.shuffle(order)
            improved = False
            for b in order:
                if self.exhausted():
                    return
                targets = self._neighbour_parts(b)
                if not targets:
                    continue
                p = self.part[b]
                if targets[0] == p and len(targets) == 1 and b in self.D[p]:
                    continue  # (try_move would find no other part, at no cost of budget)
                if self.try_move(b, targets):
                    improved = True
            if not improved:
                return


def _ew_columns(u: int, v: int, c: set[int]) -> int:
    """Edge weight favouring vertical dependencies (support / height step) over row ones."""
    return 4 if (1 in c or 3 in c) else 1


def _metis_method(ctx: _Ctx, seed: int) -> list[int]:
    rng = random.Random(seed)
    comps = ctx.components()
    candidates: list[list[int]] = []
    h = _heights(ctx)

    def ew_height(u: int, v: int, c: set[int]) -> int:
        return 1 + h[v]

    # once the time budget is spent, the remaining METIS and Louvain starts are skipped (the
    # first METIS start always runs); the seeds are drawn all the same, so without a budget
    # the starts do not depend on the clock
    allnodes = list(range(ctx.N))
    for ew in (None, _ew_columns, ew_height):
        seed_ew = rng.randrange(2**31)
        if ew is None or not ctx.expired():
            candidates.append(_metis(ctx, allnodes, ctx.n, seed_ew, ew))
    if len(comps) > 1:
        candidates.append(_pack(ctx, comps, rng.randrange(2**31)))
    if ctx.structure is not None:
        candidates.append(_columns(ctx, 0))
    candidates.append(_layered(ctx, 0))
    candidates.append(_sparse(ctx, 0))
    if ctx.N <= 3000:
        seed_louvain = rng.randrange(2**31)
        if not ctx.expired():
            g = nx.Graph()
            g.add_nodes_from(range(ctx.N))
            g.add_edges_from(ctx.edges)
            comms = nx.community.louvain_communities(g, seed=seed_louvain)
            candidates.append(_pack(ctx, [sorted(c) for c in sorted(comms, key=min)], rng.randrange(2**31)))
    # local search from every start on small graphs (from the best few on large ones), then
    # iterated local search from the two best results while the graph is small enough; once
    # the time budget is spent, the remaining starts are only repaired to balance
    budget_total = max(200_000, 400 * ctx.N)
    scored = sorted(range(len(candidates)), key=lambda k: (ctx.eq10(candidates[k]), k))
    keep = scored if ctx.N <= 2000 else scored[:2]
    results = []
    for k in keep:
        ls = _LocalSearch(ctx, candidates[k], budget_total // (2 * len(keep)))
        ls.repair(rng)
        ls.run(rng, passes=20)
        results.append(((max(ls.load) > ctx.cap + 1e-9, ls.value, max(ls.load), k), ls))
    results.sort(key=lambda r: r[0])
    best = results[0]
    if ctx.N <= 2000:
        for _, ls in results[:2]:
            if ctx.expired():
                break
            ls.budget = budget_total // 4
            ls.iterate(rng, rounds=max(20, min(150, 20_000 // ctx.N)), passes=10)
            score = (max(ls.load) > ctx.cap + 1e-9, ls.value, max(ls.load), -1)
            if score < best[0]:
                best = (score, ls)
    return best[1].part


# --------------------------------------------------------------------------------------------
# registry and entry point
# --------------------------------------------------------------------------------------------
_Method = Callable[[_Ctx, int], list[int]]
_METHODS: dict[str, _Method] = {
    "metis": _metis_method,
    "sparse": _sparse,
    "layered": _layered,
    "columns": _columns,
}
_DOCS = {
    "metis": "METIS + communities + strips, then local search on eq. 10 (Fig. 7 case C)",
    "sparse": "round-robin in placement order (Fig. 7 case A)",
    "layered": "bands of layers cut by expected time, bottom to UAV 1 (Fig. 7 case B)",
    "columns": "vertical strips along the wall cut by expected time",
}


def partition_methods() -> dict[str, str]:
    """The registered methods: ``{name: one-line description}``, default first.

    >>> list(partition_methods())
    ['metis', 'sparse', 'layered', 'columns']
    """
    return dict(_DOCS)


def make_partition(
    method: str, graph: GraphLike, model: DurationModel | None, n: int, seed: int = 0,
    *, eps: float = DEFAULT_EPS, time_budget_s: float | None = None,
    clock: Callable[[], float] | None = None,
) -> Partition:
    """Split the bricks of ``graph`` among UAVs ``1..n`` with the method named ``method``.

    ``model`` gives the expected task times the loads are balanced by (``None``: the
    default :class:`DurationModel`, or unit weights on a bare graph). ``eps`` is the balance
    tolerance of ``metis``: no UAV's expected load exceeds ``(1 + eps) * mean`` (or the
    LPT bound, if single bricks make that impossible). Same arguments, same partition.

    ``time_budget_s`` (seconds, measured with ``clock``, e.g. :func:`time.perf_counter`;
    both or neither) bounds ``metis``'s search by time as well as by work: once spent, the
    search stops with the best complete, balanced partition found so far. The first METIS
    start and the balance repair always run, so a budget of 0 returns a METIS partition
    repaired to balance. The other methods take no measurable time and ignore it. With a
    budget, the result can depend on the machine's speed.

    Raises :class:`PartitionError` for an unknown method (the message lists the known
    ones), ``n < 1``, ``eps < 0``, or a negative or clockless time budget.

    >>> g = nx.DiGraph([(2, 1), (3, 1)])
    >>> make_partition("sparse", g, None, 2).assignment[1]
    1
    >>> try:
    ...     make_partition("nope", g, None, 2)
    ... except PartitionError as e:
    ...     print(e)
    unknown partition method 'nope'; known: metis, sparse, layered, columns
    """
    fn = _METHODS.get(method)
    if fn is None:
        raise PartitionError(f"unknown partition method {method!r}; known: {', '.join(_METHODS)}")
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise PartitionError(f"the number of UAVs must be an integer >= 1, got {n!r}")
    if eps < 0:
        raise PartitionError(f"balance tolerance eps must be >= 0, got {eps}")
    if not isinstance(graph, (AssemblyGraph, nx.DiGraph)):
        raise PartitionError(f"expected an AssemblyGraph or a networkx DiGraph, got {type(graph).__name__}")
    if time_budget_s is not None:
        if clock is None:
            raise PartitionError("a partition time budget needs the clock to measure it with (e.g. time.perf_counter)")
        if not isinstance(time_budget_s, (int, float)) or isinstance(time_budget_s, bool) or not time_budget_s >= 0:
            raise PartitionError(f"the partition time budget must be a number of seconds >= 0, got {time_budget_s!r}")
    ctx = _Ctx(graph, model, n, eps, clock, time_budget_s)
    if ctx.N == 0:
        return Partition({}, n, method)
    if n == 1:
        return Partition({b: 1 for b in ctx.ids}, 1, method)
    part = fn(ctx, seed)
    return Partition(ctx.to_assignment(part), n, method)

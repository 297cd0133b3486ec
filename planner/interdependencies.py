"""Counting inter-dependencies of an allocation (paper eq. 9-10): ``conn_G``, eq. 10 and its
terms, direct and indirect inter-dependencies, and the report with the balance."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any
from types import MappingProxyType

import networkx as nx

from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.durations import DurationModel
from skymason.planner.allocation import GraphLike, Partition, PartitionError

__all__ = ['conn_of_set', 'eq10', 'eq10_terms', 'direct_interdependencies', 'indirect_interdependencies', 'InterdependencyReport', 'interdependencies', 'expected_task_times']


def digraph_of(graph: GraphLike) -> nx.DiGraph[int]:
    return graph.graph if isinstance(graph, AssemblyGraph) else graph


def successors_of(g: nx.DiGraph[int]) -> dict[int, dict[int, Any]]:
    """networkx's own successor dicts: iterating them avoids a view object per access (hot
    loops on walls of 100,000 bricks)."""
    return g._succ  # type: ignore[attr-defined, no-any-return]  # (an attribute the stubs do not declare)


def predecessors_of(g: nx.DiGraph[int]) -> dict[int, dict[int, Any]]:
    """As :func:`successors_of`, for the predecessors."""
    return g._pred  # type: ignore[attr-defined, no-any-return]


def assignment_of(partition: Partition | Mapping[int, int]) -> Mapping[int, int]:
    return partition.assignment if isinstance(partition, Partition) else partition


def check_covers(g: nx.DiGraph[int], a: Mapping[int, int]) -> None:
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
    g = digraph_of(graph)
    seen: set[int] = set()
    stack = [v for u in bricks for v in g.successors(u)]
    succ = successors_of(g)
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
    g = digraph_of(graph)
    a = assignment_of(partition)
    check_covers(g, a)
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
    g = digraph_of(graph)
    a = assignment_of(partition)
    check_covers(g, a)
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
    g = digraph_of(graph)
    a = assignment_of(partition)
    check_covers(g, a)
    total = 0
    succ = successors_of(g)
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
            for w in succ[b]:
                m |= desc[w] | (1 << pos[w])
            desc[b] = m
        for b in order:
            foreign = desc[b] & ~owner_mask[a[b]]
            if not foreign:
                continue
            arcs = sum(1 for w in succ[b] if a[w] != a[b])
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
    g = digraph_of(graph)
    a = assignment_of(partition)
    if n is None:
        n = partition.n if isinstance(partition, Partition) else max(a.values(), default=1)
    terms = eq10_terms(g, a, n)
    w = expected_task_times(graph, model)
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


def expected_task_times(graph: GraphLike, model: DurationModel | None) -> dict[int, float]:
    """Expected task time of every brick, seconds (bare graphs: ``task_s`` attribute or 1)."""
    if isinstance(graph, AssemblyGraph):
        m = model or DurationModel()
        s = graph.structure
        return {b: m.task_s(s, s.brick(b)) for b in graph.graph}
    return {b: float(d.get("task_s", 1.0)) for b, d in graph.nodes(data=True)}

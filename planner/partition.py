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
``zones``
    Work zones for the communication-less strategy's lanes (:mod:`~skymason.planner.lanes`):
    the bricks in order across the lanes, cut into contiguous runs, one per lane, each
    brick costing a UAV its expected time and the way across from its lane; the largest
    cost as small as it can be, then (within a few per cent of it) as few dependencies
    crossing the cuts as can be. Compact zones, apart but at their borders: UAVs in lanes
    work at once where their zones are far enough apart.

The rooms: :mod:`~skymason.planner.allocation` (:class:`Partition`),
:mod:`~skymason.planner.interdependencies` (eq. 9-10 and the report),
:mod:`~skymason.planner.partition_starts` (the methods) and
:mod:`~skymason.planner.partition_search` (the local search); this module is the entry point.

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

from collections.abc import Callable

import networkx as nx

from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.durations import DurationModel
from skymason.planner.allocation import GraphLike, Partition, PartitionError
from skymason.planner.interdependencies import (
    InterdependencyReport, conn_of_set, direct_interdependencies, eq10, eq10_terms,
    indirect_interdependencies, interdependencies,
)
from skymason.planner.partition_search import SearchContext
from skymason.planner.partition_starts import columns, layered, metis_method, sparse, zones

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


_Method = Callable[[SearchContext, int], list[int]]


_METHODS: dict[str, _Method] = {
    "metis": metis_method,
    "sparse": sparse,
    "layered": layered,
    "columns": columns,
    "zones": zones,
}


_DOCS = {
    "metis": "METIS + communities + strips, then local search on eq. 10 (Fig. 7 case C)",
    "sparse": "round-robin in placement order (Fig. 7 case A)",
    "layered": "bands of layers cut by expected time, bottom to UAV 1 (Fig. 7 case B)",
    "columns": "vertical strips along the wall cut by expected time",
    "zones": "work zones along the wall, one per lane, smallest largest cost, then fewest crossings",
}


def partition_methods() -> dict[str, str]:
    """The registered methods: ``{name: one-line description}``, default first.

    >>> list(partition_methods())
    ['metis', 'sparse', 'layered', 'columns', 'zones']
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
    unknown partition method 'nope'; known: metis, sparse, layered, columns, zones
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
    ctx = SearchContext(graph, model, n, eps, clock, time_budget_s)
    if ctx.N == 0:
        return Partition({}, n, method)
    if n == 1:
        return Partition({b: 1 for b in ctx.ids}, 1, method)
    part = fn(ctx, seed)
    return Partition(ctx.to_assignment(part), n, method)

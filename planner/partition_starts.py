"""The partition methods: the paper's baselines (``sparse``, ``layered``), vertical ``columns``,
``metis`` (METIS, segment and Louvain starts, each improved by the local search) and ``zones``
(work zones along the wall, one per lane of the communication-less deconfliction)."""

from __future__ import annotations

import heapq
import random
from collections.abc import Callable

import networkx as nx

from skymason.planner.allocation import PartitionError
from skymason.planner.durations import DurationModel
from skymason.planner.interdependencies import digraph_of
from skymason.planner.lanes import lane_axes, lane_pads
from skymason.planner.separation import DEFAULT_SEPARATION
from skymason.planner.partition_search import LocalSearch, SearchContext

__all__ = ['sparse', 'layered', 'columns', 'metis_method', 'zones', 'ZONE_SLACK']


def _slice_by_load(ctx: SearchContext, order: list[int]) -> list[int]:
    """Cut a sequence of bricks into n contiguous runs of about equal expected time: a brick
    goes to run floor((time before it + half its own) / mean)."""
    part = [0] * ctx.N
    acc = 0.0
    for i in order:
        p = int((acc + ctx.w[i] / 2.0) / ctx.mean) if ctx.mean > 0 else 0
        part[i] = min(max(p, 0), ctx.n - 1)
        acc += ctx.w[i]
    return part


def _placement_order(ctx: SearchContext) -> list[int]:
    """A placement order, dependencies first, ties by brick id (as
    :meth:`AssemblyGraph.topological_order`)."""
    g = digraph_of(ctx.graph)
    return [ctx.index[b] for b in nx.lexicographical_topological_sort(g.reverse(copy=False))]


def _heights(ctx: SearchContext) -> list[int]:
    """Longest path (in arcs) from each brick down to a brick with no dependency."""
    h = [0] * ctx.N
    for i in sorted(range(ctx.N), key=lambda i: -ctx.rank[i]):  # dependencies first
        if ctx.succ[i]:
            h[i] = 1 + max(h[j] for j in ctx.succ[i])
    return h


def sparse(ctx: SearchContext, seed: int) -> list[int]:
    part = [0] * ctx.N
    for k, i in enumerate(_placement_order(ctx)):
        part[i] = k % ctx.n
    return part


def _layer_key(ctx: SearchContext) -> Callable[[int], tuple[float, ...]]:
    s = ctx.structure
    if s is not None:
        def key(i: int) -> tuple[float, ...]:
            b = s.brick(ctx.ids[i])
            return (b.layer, b.segment, b.start_m, b.id)
        return key
    h = _heights(ctx)
    return lambda i: (h[i], ctx.ids[i])


def layered(ctx: SearchContext, seed: int) -> list[int]:
    return _slice_by_load(ctx, sorted(range(ctx.N), key=_layer_key(ctx)))


def _column_order(ctx: SearchContext) -> list[int]:
    s = ctx.structure
    if s is None:
        raise PartitionError("method 'columns' needs an AssemblyGraph (brick positions), not a bare graph")

    def key(i: int) -> tuple[float, ...]:
        b = s.brick(ctx.ids[i])
        return (b.segment, round(b.centre_m, 6), b.layer, b.id)

    return sorted(range(ctx.N), key=key)


def columns(ctx: SearchContext, seed: int) -> list[int]:
    return _slice_by_load(ctx, _column_order(ctx))


def _metis(ctx: SearchContext, nodes: list[int], k: int, seed: int, eweight: Callable[[int, int, set[int]], int] | None,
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


def _pack(ctx: SearchContext, groups: list[list[int]], seed: int) -> list[int]:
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


def _ew_columns(u: int, v: int, c: set[int]) -> int:
    """Edge weight favouring vertical dependencies (support / height step) over row ones."""
    return 4 if (1 in c or 3 in c) else 1


def metis_method(ctx: SearchContext, seed: int) -> list[int]:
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
        candidates.append(columns(ctx, 0))
    candidates.append(layered(ctx, 0))
    candidates.append(sparse(ctx, 0))
    if ctx.N <= 3000:
        seed_louvain = rng.randrange(2**31)
        if not ctx.expired():
            g: nx.Graph[int] = nx.Graph()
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
        ls = LocalSearch(ctx, candidates[k], budget_total // (2 * len(keep)))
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


ZONE_WEIGHT = 3.0
"""How much more a second of a UAV's way across the wall costs, per UAV share of bricks within
the separation's reach of the brick (``zones``): where the wall is one conflict zone (every slot
within reach of every other), a long way across keeps everybody else's work waiting, and lanes
far off such a wall get little of it."""

ZONE_SLACK = 0.05
"""How much over the least achievable largest load (a fraction of it) ``zones`` may let a UAV's
load grow to cut the wall where fewer dependencies cross."""


def zones(ctx: SearchContext, seed: int) -> list[int]:
    """Work zones along the wall, one per lane (:mod:`skymason.planner.lanes`: lanes parallel,
    from the stock toward the wall, UAV by UAV across): the bricks in order across the lanes,
    cut into ``n`` contiguous runs, run k to the UAV of the k-th lane from the left. A brick
    costs a UAV its expected task time plus the way across from its lane and back (its level
    leg, at cruise speed), the more so where many bricks are within the separation's reach of
    it (:data:`ZONE_WEIGHT`): the cuts first make the largest cost as small as it can be (a UAV
    whose lane is off the wall gets little or nothing), then, within :data:`ZONE_SLACK` of it,
    cross as few dependencies as they can (the second criterion, eq. 10's direct part)."""
    s = ctx.structure
    if s is None:
        raise PartitionError("method 'zones' needs an AssemblyGraph (brick positions), not a bare graph")
    n, N = ctx.n, ctx.N
    u, v = lane_axes(s)
    pads = lane_pads(s, n, DEFAULT_SEPARATION.horizontal_m + 0.55)  # as the simulated lanes lay them out
    speed = (ctx.model or DurationModel()).cruise_speed_m_s
    lane_x = [p.north_m * v[0] + p.east_m * v[1] for p in pads]
    lanes = sorted(range(n), key=lambda k: (lane_x[k], k))  # parts, left to right
    pos = [s.brick(b).pose.position for b in ctx.ids]
    x = [p.north_m * v[0] + p.east_m * v[1] for p in pos]
    y = [p.north_m * u[0] + p.east_m * u[1] for p in pos]
    order = sorted(range(N), key=lambda i: (round(x[i], 6), round(y[i], 6), s.brick(ctx.ids[i]).layer, ctx.ids[i]))
    # how contended each brick's neighbourhood is: the bricks within the separation's reach of
    # it, in UAV shares (a way across there keeps that many UAVs' work waiting)
    reach = DEFAULT_SEPARATION.horizontal_m + 0.05
    share = max(N / n, 1.0)
    busy = [sum(1 for j in range(N) if (x[i] - x[j]) ** 2 + (y[i] - y[j]) ** 2 < reach * reach) / share
            for i in range(N)] if N <= 3000 else [1.0] * N
    # prefix sums of each lane's costs, in that order
    pre: list[list[float]] = []
    for k in lanes:
        acc, row = 0.0, [0.0]
        for i in order:
            acc += ctx.w[i] + 2.0 * (1.0 + ZONE_WEIGHT * busy[i]) * abs(x[i] - lane_x[k]) / speed
            row.append(acc)
        pre.append(row)

    def greedy(cap: float) -> list[int] | None:
        """Cut points (run r is order[cuts[r]:cuts[r + 1]]) taking as much as fits each lane."""
        cuts, j = [0], 0
        for r in range(n):
            row = pre[r]
            lo, hi = j, N
            while lo < hi:  # the furthest end with row[end] - row[j] <= cap
                mid = (lo + hi + 1) // 2
                if row[mid] - row[j] <= cap + 1e-9:
                    lo = mid
                else:
                    hi = mid - 1
            j = lo
            cuts.append(j)
        return cuts if j == N else None

    lo, hi = 0.0, max(row[-1] for row in pre)
    for _ in range(60):
        mid = (lo + hi) / 2
        if greedy(mid) is None:
            lo = mid
        else:
            hi = mid
    cuts = greedy(hi)
    assert cuts is not None  # (hi is always feasible: every brick in one run fits it)
    if N <= 5000:
        cuts = _fewest_crossings(ctx, order, pre, hi * (1.0 + ZONE_SLACK)) or cuts
    part = [0] * N
    for r in range(n):
        for i in order[cuts[r]:cuts[r + 1]]:
            part[i] = lanes[r]
    return part


def _fewest_crossings(ctx: SearchContext, order: list[int], pre: list[list[float]], cap: float) -> list[int] | None:
    """Cut points into ``len(pre)`` runs, each run's cost (``pre``: prefix sums per run) within
    ``cap``, crossed by as few dependency arcs as can be (an arc counts once per cut it spans),
    ties to the earliest cuts; ``None`` if none fits."""
    N, n = len(order), len(pre)
    at = [0] * N
    for r, i in enumerate(order):
        at[i] = r
    span = [0] * (N + 2)
    for a, b in ctx.edges:
        p, q = sorted((at[a], at[b]))
        if p != q:  # cutting at c (between positions c - 1 and c) separates them for p < c <= q
            span[p + 1] += 1
            span[q + 1] -= 1
    cut_cost = [0] * (N + 1)
    run = 0
    for c in range(N + 1):
        run += span[c]
        cut_cost[c] = run if 0 < c < N else 0
    INF = float("inf")
    best = [0.0] + [INF] * N  # best[j]: fewest crossings with the runs so far ending at j
    back: list[list[int]] = []
    for r in range(n):
        row = pre[r]
        new = [INF] * (N + 1)
        arg = [0] * (N + 1)
        dq: list[int] = []  # candidate starts j, increasing best[j] + cut_cost[j] (a monotone deque)
        head = 0
        j = 0
        for i in range(N + 1):
            while j <= i:  # starts up to i may begin the run ending at i
                val = best[j] + cut_cost[j]
                while len(dq) > head and best[dq[-1]] + cut_cost[dq[-1]] > val:
                    dq.pop()
                dq.append(j)
                j += 1
            while head < len(dq) and row[i] - row[dq[head]] > cap + 1e-9:
                head += 1
            if head < len(dq):
                k = dq[head]
                if best[k] < INF:
                    new[i], arg[i] = best[k] + cut_cost[k], k
        back.append(arg)
        best = new
    if best[N] == INF:
        return None
    cuts = [N]
    for r in range(n - 1, -1, -1):
        cuts.append(back[r][cuts[-1]])
    return cuts[::-1]

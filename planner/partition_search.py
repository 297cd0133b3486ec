"""The local search of the ``metis`` partition: the index-based view of the graph it works on
(:class:`SearchContext`, with the caller's optional time budget) and the search itself
(:class:`LocalSearch`: boundary moves that lower eq. 10 under the load cap, repair, iterated
perturbation), bounded by work units."""

from __future__ import annotations

import heapq
import random
from collections.abc import Callable, Iterable

import networkx as nx

from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.durations import DurationModel
from skymason.planner.structure import Structure
from skymason.planner.allocation import GraphLike
from skymason.planner.interdependencies import digraph_of, expected_task_times, predecessors_of, successors_of

Snapshot = tuple[list[int], list[set[int]], list[set[int]], list[int], list[float]]
"""A search state (part, A, D, T, load) to come back to."""

__all__ = ['SearchContext', 'LocalSearch', 'lpt_bound', 'count_in']


class SearchContext:
    """Index-based view of the graph: bricks 0..N-1 in id order, adjacency lists, weights."""

    def __init__(self, graph: GraphLike, model: DurationModel | None, n: int, eps: float,
                 clock: Callable[[], float] | None = None, time_budget_s: float | None = None) -> None:
        g = digraph_of(graph)
        self.clock = clock
        self.deadline = None if clock is None or time_budget_s is None else clock() + time_budget_s
        self.spent = False
        self.graph = graph
        self.model = model
        self.structure: Structure | None = graph.structure if isinstance(graph, AssemblyGraph) else None
        self.ids: list[int] = sorted(g)
        self.index = {b: i for i, b in enumerate(self.ids)}
        ix = self.index
        succ, pred = successors_of(g), predecessors_of(g)
        self.succ: list[list[int]] = [sorted(ix[v] for v in succ[b]) for b in self.ids]
        self.pred: list[list[int]] = [sorted(ix[u] for u in pred[b]) for b in self.ids]
        self.edges: list[tuple[int, int]] = [(ix[u], ix[v]) for u, v in g.edges]
        self.constraint: list[set[int]] = [set(d.get("constraint", ())) for _, _, d in g.edges(data=True)]
        wmap = expected_task_times(graph, model)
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
        self.cap = max((1.0 + eps) * self.mean, lpt_bound(self.w, n))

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


def count_in(d: set[int], part: list[int], p: int) -> int:
    return sum(1 for v in d if part[v] == p)


def lpt_bound(w: list[float], n: int) -> float:
    """Max load of a longest-processing-time-first packing of single bricks into n UAVs:
    an achievable max load (<= 4/3 of the optimum), used so the cap is always feasible."""
    loads = [0.0] * n
    heap = [(0.0, p) for p in range(n)]
    for x in sorted(w, reverse=True):
        load, p = heapq.heappop(heap)
        loads[p] = load + x
        heapq.heappush(heap, (loads[p], p))
    return max(loads, default=0.0)


class LocalSearch:
    """Moves boundary bricks between parts while eq. 10 drops (or stays equal and the two
    loads get more even), keeping every load <= cap. Maintains A_p, conn(A_p) and the eq. 10
    terms incrementally; every brick visited while evaluating a move costs one unit of
    ``budget``, so the search is bounded without a clock."""

    def __init__(self, ctx: SearchContext, part: list[int], budget: int) -> None:
        self.ctx = ctx
        self.part = list(part)
        self.A: list[set[int]] = [set() for _ in range(ctx.n)]
        for i, p in enumerate(self.part):
            self.A[p].add(i)
        self.D = ctx.conn_sets(self.part)
        self.T = [len(d) - count_in(d, self.part, p) for p, d in enumerate(self.D)]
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

    def snapshot(self) -> Snapshot:
        return (list(self.part), [set(a) for a in self.A], [set(d) for d in self.D], list(self.T), list(self.load))

    def restore(self, snap: Snapshot) -> None:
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

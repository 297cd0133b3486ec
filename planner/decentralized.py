"""The communication-less agent (paper section V-B, Algorithm 3).

Each UAV runs its own :class:`CommunicationlessAgent`. It knows only the assembly graph, the
offline partition (its own subset A_i, and which bricks belong to others) and what it
*observes* of the construction, C(t). It never receives a message from another agent or a
planner. Like the centralized planner it is sans-IO: the runtime calls
:meth:`CommunicationlessAgent.decide` with the observed set of placed bricks and the mission
time, and gets a decision back.

Algorithm 3, as implemented:

1. *Future construction estimate* Ĉ_i(t): start from C(t); walk the topological order and
   add every open brick of *another* UAV that is feasible in the estimate so far (the bricks
   others can place in the best hypothesis, never one that waits on an open brick of r_i).
2. *Classification* of r_i's open tasks (eq. 13-16): safe S_i (dependencies in C), risky
   R_i (dependencies in Ĉ_i, not all in C), the rest unfeasible.
3. *Decision* between the best safe and the best risky brick (by the heuristic) with a
   policy: ``uniform`` (the paper's: either, with probability 1/2), ``cautious`` (safe
   first) or ``unblocking`` (the one more open bricks of other UAVs depend on).
4. *Emergent re-allocation*: a chosen risky brick puts the agent in an observation state;
   when it becomes feasible it is executed; after ``threshold_s`` seconds, the agent takes
   the best safe brick if there is one, otherwise it re-allocates to itself a feasible brick
   among the (direct or indirect) dependencies of the blocked brick, the closest one by
   shortest path (eq. 18): it presumes the owner failed.
5. When its own subset is done and the wall is not, the agent *extends* its cluster: it
   watches the feasible open brick of another UAV that the owner would place last (worst
   heuristic score) and takes it over if it is still open after ``threshold_s`` seconds.

``takeover="threshold"`` is the paper's rule above. ``takeover="progress"`` is skymason's
refinement, still without any message: since every agent knows the offline partition, the
bricks it *sees appear* on the wall tell it which UAVs are still working. An owner is presumed
failed only when none of its bricks has appeared for ``liveness_s`` seconds; a blocked risky
brick is taken over (eq. 18) only from a presumed-failed owner, and an idle agent extends its
cluster only into the subset of a presumed-failed owner, or of one with at least
``steal_min_open`` open bricks left (it takes the brick that owner would place last, so the two
rarely meet at the same slot).

Cost. The agent keeps Ĉ_i(t), S_i, R_i and the open feasible bricks *incrementally*: per-brick
counters of the dependencies missing from C(t) and from Ĉ_i(t), updated from what changed since
the previous observation, as the centralized planner does; a decision costs what changed, not
the wall. Over a mission an agent touches each brick and dependency a bounded number of times.
What every agent of a graph shares (the topological order, the bricks by position, their
dependencies) is built once per :class:`~skymason.planner.assembly_graph.AssemblyGraph`, and what every
agent of a partition shares (its owners) once per partition.

An observation is any set of brick ids. One that is a *prefix view* of an append-only record
of the wall (:class:`skymason.vehicles.simulated.SiteSnapshot`) offers ``observer_cache``, a dict shared
by every view of that record, and ``changes_since(earlier)``, the bricks that appeared since
an earlier view (in order; ``None`` if it cannot tell): the agents observing that wall then
share one log of it, extended by the delta, each following it at its own prefix, and a
decision never looks at the rest of the wall. Any other observation (a MAVLink vehicle's
frozenset) is compared with the previous one (set differences, bricks that disappeared
included) into a log of the agent's own.
"""

from __future__ import annotations

import random
from collections.abc import Collection, Iterable, Mapping, Set as AbstractSet
from dataclasses import dataclass
from types import MappingProxyType

import networkx as nx

from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.errors import UnknownHeuristicError
from skymason.planner.heuristics import Heuristic, choice_set, make_heuristic

__all__ = ["CommunicationlessAgent", "Execute", "Observe", "Finished", "Classification", "POLICIES", "TAKEOVERS"]

POLICIES = ("uniform", "cautious", "unblocking")
TAKEOVERS = ("threshold", "progress")


@dataclass(frozen=True, kw_only=True, slots=True)
class Execute:
    """Pick and place ``brick``. ``kind``: ``safe``, ``risky`` (own bricks), ``reallocated``
    (eq. 18 takeover of another UAV's brick) or ``extension`` (own subset done)."""

    brick: int
    kind: str


@dataclass(frozen=True, kw_only=True, slots=True)
class Observe:
    """Keep observing the construction (``target`` is the brick waited for, if any)."""

    target: int | None
    since_s: float


@dataclass(frozen=True, kw_only=True, slots=True)
class Finished:
    """The construction is complete."""


@dataclass(frozen=True, slots=True)
class Classification:
    """The agent's view at one instant: Ĉ_i(t), S_i(t), R_i(t), U_i(t) (eq. 12-16)."""

    estimate: frozenset[int]
    safe: frozenset[int]
    risky: frozenset[int]
    unfeasible: frozenset[int]


class _Owners:
    """What every agent of one partition shares: the owner of each brick (by id and by
    position in the topological order) and each UAV's bricks."""

    __slots__ = ("assignment", "owner", "of_pos", "positions", "uavs")

    def __init__(self, ix: _GraphIndex, assignment: Mapping[int, int]) -> None:
        self.assignment = assignment  # kept: identifies the partition (and keeps its id unique)
        self.owner = dict(assignment)
        get = self.owner.get
        self.of_pos = [get(b, 0) for b in ix.order]
        self.positions: dict[int, list[int]] = {}
        for i, u in enumerate(self.of_pos):
            self.positions.setdefault(u, []).append(i)
        self.uavs = frozenset(self.owner.values())


class _GraphIndex:
    """What every agent of one graph shares, built once per graph: the bricks by position in
    the topological order (dependencies first), their dependencies and dependents as
    positions, and how many dependencies each has."""

    __slots__ = ("order", "pos", "deps", "dependents", "ndeps", "roots", "all", "n", "_owners")

    def __init__(self, graph: AssemblyGraph) -> None:
        order = self.order = graph.order
        pos = self.pos = {b: i for i, b in enumerate(order)}
        self.deps = [tuple(pos[d] for d in graph.deps[b]) for b in order]
        self.dependents = [tuple(pos[p] for p in graph.dependents[b]) for b in order]
        nd = [len(d) for d in self.deps]
        # counters fit in a byte but for an expert-made brick of 255+ dependencies
        self.ndeps: bytes | list[int] = bytes(nd) if max(nd, default=0) < 256 else nd
        self.roots = tuple(i for i, k in enumerate(nd) if k == 0)
        self.all = frozenset(order)
        self.n = len(order)
        self._owners: list[_Owners] = []

    def owners(self, assignment: Mapping[int, int]) -> _Owners:
        """The shared owners of a read-only assignment (a :class:`~skymason.planner.partition.Partition`'s),
        built once for the last few partitions; a plain mapping gets its own (it may change)."""
        if type(assignment) is not MappingProxyType:
            return _Owners(self, assignment)
        for o in self._owners:
            if o.assignment is assignment:
                return o
        o = _Owners(self, assignment)
        self._owners = [o] + self._owners[:7]
        return o

    def counters(self, initial: bytes | list[int] | None = None) -> bytearray | list[int]:
        if isinstance(self.ndeps, bytes):
            return bytearray(initial) if initial is not None else bytearray(self.n)
        return list(initial) if initial is not None else [0] * self.n


_NEVER = 1 << 62
"""A log index or prefix length for what has not happened (yet)."""


class _WallLog:
    """An append-only record of the bricks seen appear on a wall, in order, and what follows
    for every prefix of it: when each brick appeared (``seq``: its index), from which prefix
    length on all its dependencies had (``ready_at``), the bricks in the order they got there
    (``ready``, with ``ready_upto[k]`` of them by prefix ``k``), and the open bricks with every
    dependency on the wall (``frontier``, after the whole log). Positions are those of the
    graph index. Every agent that observes one wall (a prefix of its record each) shares one
    log; an agent whose observations are no such prefix keeps a log of its own."""

    __slots__ = ("ix", "shared", "seq", "ready_at", "miss", "log", "ready", "ready_upto", "frontier", "first_hole",
                 "last", "broken")

    def __init__(self, ix: _GraphIndex, *, shared: bool) -> None:
        n = ix.n
        self.ix = ix
        self.shared = shared
        self.seq = [_NEVER] * n
        ready_at = self.ready_at = [_NEVER] * n
        for i in ix.roots:
            ready_at[i] = 0
        self.miss = ix.counters(ix.ndeps)  # dependencies not in the log
        self.log: list[int] = []
        self.ready: list[int] = []
        self.ready_upto = [0]
        self.frontier = {ix.order[i] for i in ix.roots}
        self.first_hole = _NEVER  # index of the first brick that appeared before one of its dependencies
        self.last: Collection[int] | None = None  # the last observation appended (shared logs)
        self.broken = False  # the record showed a brick twice or one the graph does not know

    def extend(self, positions: Iterable[int]) -> bool:
        """Append bricks (positions) that appeared; ``False`` if one already had."""
        seq, ready_at, miss, log, ready = self.seq, self.ready_at, self.miss, self.log, self.ready
        order, dependents = self.ix.order, self.ix.dependents
        frontier = self.frontier
        for x in positions:
            if seq[x] != _NEVER:
                return False
            j = len(log)
            seq[x] = j
            log.append(x)
            if miss[x]:
                if self.first_hole == _NEVER:
                    self.first_hole = j
            else:
                frontier.discard(order[x])
            for p in dependents[x]:
                m = miss[p] - 1
                miss[p] = m
                if m == 0:
                    ready_at[p] = j + 1
                    ready.append(p)
                    if seq[p] == _NEVER:
                        frontier.add(order[p])
            self.ready_upto.append(len(ready))
        return True

    def advance(self, observed: Collection[int]) -> bool:
        """Extend the log to cover ``observed``, a prefix of the record (``False`` if this log
        cannot follow the record: the observer must diff)."""
        if self.broken:
            return False
        n = len(self.log)
        if len(observed) <= n:
            return True
        delta = getattr(observed, "changes_since", None)
        new = delta(self.last) if delta is not None and self.last is not None else None
        if new is None:
            new = list(observed)[n:]  # a prefix view lists its bricks in the order they appeared
        pos = self.ix.pos
        positions = [pos.get(b, -1) for b in new]
        if -1 in positions or not self.extend(positions):
            self.broken = True
            return False
        self.last = observed
        return True

    def frontier_at(self, k: int) -> AbstractSet[int]:
        """The open bricks whose dependencies are all among the first ``k`` (read-only)."""
        if k == len(self.log):
            return self.frontier
        ready_at, pos, order = self.ready_at, self.ix.pos, self.ix.order
        out = {b for b in self.frontier if ready_at[pos[b]] <= k}
        out.update(order[x] for x in self.log[k:] if ready_at[x] <= k)
        return out


class CommunicationlessAgent:
    """Algorithm 3 for UAV ``uav`` given the offline ``assignment`` (brick -> UAV 1..n)."""

    def __init__(
        self,
        uav: int,
        graph: AssemblyGraph,
        assignment: Mapping[int, int],
        *,
        threshold_s: float = 5.0,
        policy: str = "uniform",
        heuristic: str | Heuristic = "h3",
        seed: int = 0,
        takeover: str = "threshold",
        liveness_s: float = 25.0,
        steal_min_open: int = 3,
    ) -> None:
        if takeover not in TAKEOVERS:
            raise UnknownHeuristicError(f"unknown takeover rule {takeover!r}; choose one of {', '.join(TAKEOVERS)}")
        if policy not in POLICIES:
            raise UnknownHeuristicError(f"unknown decision policy {policy!r}; choose one of {', '.join(POLICIES)}")
        self.uav = uav
        self.graph = graph
        ix = self._ix = graph.derived("communicationless-index", lambda: _GraphIndex(graph))
        ow = self._owners = ix.owners(assignment)
        self.owner = ow.owner  # shared by the agents of one partition: read-only
        self._mine_pos = ow.positions.get(uav, [])
        order = ix.order
        self.mine = frozenset(order[i] for i in self._mine_pos)
        extra = [b for b, u in ow.owner.items() if u == uav and b not in ix.pos] if len(ow.owner) != ix.n else []
        if extra:  # owned bricks the graph does not know: never placed, as before
            self.mine = self.mine | frozenset(extra)
        self.threshold_s = threshold_s
        self.policy = policy
        self.rng = random.Random(f"{seed}/agent/{uav}")
        self.heuristic = (make_heuristic(heuristic, graph.structure, self.rng, graph)
                          if isinstance(heuristic, str) else heuristic)
        self._deps = graph.deps
        self._all = ix.all
        self._target: int | None = None  # risky brick under observation, or extension target
        self._target_kind: str | None = None
        self._since = 0.0
        self.decisions: dict[str, int] = {"safe": 0, "risky": 0, "reallocated": 0, "extension": 0}
        self.takeover = takeover
        self.liveness_s = liveness_s
        self.steal_min_open = steal_min_open
        self._last_progress: dict[int, float] = {u: 0.0 for u in ow.uavs}
        self._rank = sorted(ow.uavs | {uav}).index(uav)
        self._log: _WallLog | None = None  # the record the view follows (set at the first observation)
        self._k = 0  # the view is the first _k bricks of that record
        self._last: Collection[int] | None = None  # the observation the view is in sync with
        self._pending: list[int] = []  # positions of bricks seen appear, their owners' progress not yet stamped
        self._unknown: frozenset[int] = frozenset()  # observed ids the graph does not know

    # -- the incremental view of C(t) and Ĉ_i(t) ---------------------------------------------
    def _reset(self, log: _WallLog) -> None:
        """Start the view on ``log`` from an empty wall: Ĉ_i(∅) is every brick that does not
        (transitively) depend on one of r_i's own."""
        ix = self._ix
        n = ix.n
        est = self._est = bytearray(b"\x01") * n  # in Ĉ_i(t)
        miss_est = self._miss_est = ix.counters()  # dependencies not in Ĉ_i(t)
        dependents = ix.dependents
        blocked = list(self._mine_pos)
        for i in blocked:
            est[i] = 0
        k = 0
        while k < len(blocked):
            for p in dependents[blocked[k]]:
                miss_est[p] += 1
                if est[p]:
                    est[p] = 0
                    blocked.append(p)
            k += 1
        order, ndeps = ix.order, ix.ndeps
        self._safe = choice_set(self.heuristic, (order[i] for i in self._mine_pos if ndeps[i] == 0))
        self._risky = choice_set(self.heuristic, (order[i] for i in self._mine_pos if ndeps[i] and not miss_est[i]))
        self._open = {u: len(ps) for u, ps in self._owners.positions.items()}  # per owner: not in C(t)
        if len(self.owner) != n:  # owned ids the graph does not know count as open
            for b, u in self.owner.items():
                if b not in ix.pos:
                    self._open[u] = self._open.get(u, 0) + 1
        self._log = log
        self._k = 0

    def _sync(self, observed: Collection[int]) -> None:
        """Bring the view in line with ``observed`` (the bricks that appeared are kept in
        ``_pending`` until :meth:`decide` stamps their owners' progress)."""
        last = self._last
        if observed is last and not isinstance(observed, (set, list, dict)):  # the same immutable view
            return
        cache = getattr(observed, "observer_cache", None)
        if cache is not None:  # a prefix of a record other observers share: one log for all
            log = cache.get(self._ix)
            if log is None:
                log = cache[self._ix] = _WallLog(self._ix, shared=True)
            if log.advance(observed):
                k = len(observed)
                if log is self._log and k >= self._k:
                    self._advance(k)
                else:
                    self._switch(log, k)
                self._unknown = frozenset()
                self._last = observed
                return
        self._diff(observed)
        self._last = observed

    def _diff(self, observed: Collection[int]) -> None:
        """Sync with an observation that is no shared prefix: set differences with the view,
        kept in a log of the agent's own."""
        if not isinstance(observed, AbstractSet):
            observed = set(observed)
        pos = self._ix.pos
        present: list[int] = []
        unknown: list[int] = []
        for b in observed:
            i = pos.get(b)
            if i is None:
                unknown.append(b)
            else:
                present.append(i)
        self._unknown = frozenset(unknown)
        log = self._log
        if log is not None and not log.shared:
            seq = log.seq
            new = [i for i in present if seq[i] == _NEVER]
            if len(log.log) + len(new) == len(present):  # nothing disappeared
                if new:
                    new.sort()  # dependencies first: a brick seen with its dependencies is no hole
                    log.extend(new)
                    self._advance(len(log.log))
                return
        fresh = _WallLog(self._ix, shared=False)
        present.sort()
        fresh.extend(present)
        self._switch(fresh, len(fresh.log))

    def _switch(self, log: _WallLog, k: int) -> None:
        """Start the view again, on ``log`` at prefix ``k`` (the first observation, one that
        lost bricks, one from another source): what it shows that the old view did not is
        progress."""
        old, old_k = self._log, self._k
        if self.takeover != "threshold":
            entries = log.log[:k]
            if old is None:
                added = entries
            else:
                oseq = old.seq
                added = [x for x in entries if oseq[x] >= old_k]
            seq = log.seq
            self._pending = [x for x in self._pending if seq[x] < k] + added
        self._reset(log)
        self._advance(k, record=False)

    def _advance(self, k: int, record: bool = True) -> None:
        """The view goes from prefix ``self._k`` of its log to prefix ``k``."""
        k0 = self._k
        if k <= k0:
            return
        log = self._log
        assert log is not None  # (set by the first _sync, which every caller has run)
        entries, seq, ready_at = log.log, log.seq, log.ready_at
        ix = self._ix
        order, dependents = ix.order, ix.dependents
        est, miss_est = self._est, self._miss_est
        of, me = self._owners.of_pos, self.uav
        safe, risky, open_ = self._safe, self._risky, self._open
        for j in range(k0, k):
            x = entries[j]
            o = of[x]
            open_[o] -= 1
            if o == me:
                b = order[x]
                safe.discard(b)
                risky.discard(b)
            if not est[x]:  # Ĉ_i grows: x and what no longer waits on an open brick of r_i
                est[x] = 1
                stack = [x]
                while stack:
                    for p in dependents[stack.pop()]:
                        m = miss_est[p] - 1
                        miss_est[p] = m
                        if m == 0 and not est[p]:
                            if of[p] == me:
                                if ready_at[p] > k:
                                    risky.add(order[p])
                            else:
                                est[p] = 1
                                stack.append(p)
        ready = log.ready
        for p in ready[log.ready_upto[k0]:log.ready_upto[k]]:  # every dependency now on the wall
            if of[p] == me and seq[p] >= k:
                b = order[p]
                safe.add(b)
                risky.discard(b)
        if record and self.takeover != "threshold":
            self._pending.extend(entries[k0:k])
        self._k = k

    def _stamp_progress(self, now: float) -> None:
        log = self._log
        assert log is not None  # (set by the first _sync, which every caller has run)
        progress, of, seq, k = self._last_progress, self._owners.of_pos, log.seq, self._k
        for x in self._pending:
            if seq[x] < k:  # (still) on the wall
                progress[of[x]] = now
        self._pending = []

    # -- what the wall tells about the others (takeover="progress") ---------------------------
    def presumed_failed(self, uav: int, now: float) -> bool:
        """True if no brick of ``uav``'s subset has appeared for ``liveness_s`` seconds."""
        return now - self._last_progress.get(uav, 0.0) >= self.liveness_s

    def _may_take(self, b: int, now: float, *, extension: bool) -> bool:
        if self.takeover == "threshold":
            return True
        j = self.owner[b]
        if j == self.uav or self.presumed_failed(j, now):
            return True
        return extension and self._open.get(j, 0) >= self.steal_min_open

    # -- Algorithm 3, parts 1-2 -------------------------------------------------------------
    def _feasible(self, b: int) -> bool:
        """Every dependency of ``b`` in C(t) (the view's)."""
        log = self._log
        assert log is not None  # (set by the first _sync, which every caller has run)
        return log.ready_at[self._ix.pos[b]] <= self._k

    def _in_obs(self, b: int) -> bool:
        i = self._ix.pos.get(b)
        log = self._log
        assert log is not None  # (set by the first _sync, which every caller has run)
        return log.seq[i] < self._k if i is not None else b in self._unknown

    def estimate(self, observed: Collection[int]) -> set[int]:
        """Ĉ_i(t) as Algorithm 3 computes it."""
        self._sync(observed)
        est, order = self._est, self._ix.order
        return {order[i] for i in range(self._ix.n) if est[i]} | self._unknown

    def classify(self, observed: Collection[int]) -> Classification:
        """S_i, R_i, U_i (eq. 13-16) of the open own tasks, with Ĉ_i."""
        est = self.estimate(observed)
        own_open = {b for b in self.mine if not self._in_obs(b)}
        safe, risky = frozenset(self._safe), frozenset(self._risky)
        return Classification(frozenset(est), safe, risky, frozenset(own_open - safe - risky))

    # -- decision ---------------------------------------------------------------------------
    def decide(self, observed: Collection[int], now: float) -> Execute | Observe | Finished:
        """The next decision given the observed placed bricks at mission time ``now`` (s)."""
        self._sync(observed)
        if self._k == self._ix.n:  # every brick of the graph is on the wall
            return Finished()
        if self._pending:
            self._stamp_progress(now)
        if self._target is not None:
            d = self._observing(now)
            if d is not None:
                return d
        safe, risky = self._safe, self._risky
        if not safe and not risky:
            return self._extend(now)
        best_safe = self.heuristic.choose(safe) if safe else None
        best_risky = self.heuristic.choose(risky) if risky else None
        choice = self._decision(best_safe, best_risky)
        if choice == best_safe:
            return self._execute(choice, "safe")
        self._target, self._target_kind, self._since = choice, "risky", now
        return Observe(target=choice, since_s=now)

    def _decision(self, safe: int | None, risky: int | None) -> int:
        if safe is None or risky is None:
            return safe if risky is None else risky  # type: ignore[return-value]
        if self.policy == "cautious":
            return safe
        if self.policy == "unblocking":
            return risky if self._blocking(risky) > self._blocking(safe) else safe
        return safe if self.rng.random() < 0.5 else risky

    def _blocking(self, b: int) -> int:
        """How many open bricks of other UAVs depend (directly) on ``b``."""
        return sum(1 for p in self.graph.dependents[b] if not self._in_obs(p) and self.owner.get(p) != self.uav)

    def _observing(self, now: float) -> Execute | Observe | None:
        b, kind = self._target, self._target_kind
        assert b is not None
        if self._in_obs(b):  # someone placed it: choose again
            self._target = None
            return None
        if kind == "risky":
            if self._feasible(b):
                return self._execute(b, "risky")
            if now - self._since < self.threshold_s:
                return Observe(target=b, since_s=self._since)
            if self._safe:
                return self._execute(self.heuristic.choose(self._safe), "safe")
            r = self._reallocation(b, now)
            if r is None:  # every candidate's owner still shows progress: keep observing
                return Observe(target=b, since_s=self._since)
            return self._execute(r, "reallocated")
        # extension: take the watched brick over if its owner did not place it in time
        if not self._feasible(b):
            self._target = None
            return None
        if now - self._since < self.threshold_s:
            return Observe(target=b, since_s=self._since)
        return self._execute(b, "extension")

    def _extend(self, now: float) -> Execute | Observe:
        log = self._log
        assert log is not None  # (set by the first _sync, which every caller has run)
        frontier = log.frontier_at(self._k)
        cands = frontier if self.takeover == "threshold" else [b for b in frontier if self._may_take(b, now, extension=True)]
        if not cands:
            return Observe(target=None, since_s=now)
        # the brick its owner would place last: worst heuristic score
        score = getattr(self.heuristic, "score", None)
        key = (lambda b: (-score[b], -b)) if score is not None else (lambda b: -b)
        if self.takeover == "threshold":
            target = min(cands, key=key)
        else:
            target = self._spread(sorted(cands, key=key))
        self._target, self._target_kind, self._since = target, "extension", now
        return Observe(target=target, since_s=now)

    def shortest_path_reallocation(self, obs: Collection[int], blocked: int, now: float = 0.0) -> int | None:
        """b_reall (eq. 18): a feasible open brick among the dependencies of ``blocked``,
        the one closest to it by shortest path (ties by heuristic, then id). With
        ``takeover="progress"`` only bricks of presumed-failed owners qualify (``None`` if
        there is none yet)."""
        self._sync(obs)
        return self._reallocation(blocked, now)

    def _reallocation(self, blocked: int, now: float) -> int | None:
        log = self._log
        assert log is not None  # (set by the first _sync, which every caller has run)
        if log.first_hole < self._k:  # a wall seen with holes: open dependencies may lie behind placed ones
            dist = nx.single_source_shortest_path_length(self.graph.graph, blocked)
        else:
            dist = self._open_distances(blocked, first_feasible=self.takeover == "threshold")
        ready_at, pos, k = log.ready_at, self._ix.pos, self._k
        cands = [b for b in dist if b != blocked and not self._in_obs(b) and ready_at[pos[b]] <= k
                 and self._may_take(b, now, extension=False)]
        if not cands:
            return None
        best = min(dist[b] for b in cands)
        if self.takeover == "threshold":
            return self.heuristic.choose([b for b in cands if dist[b] == best])
        score = getattr(self.heuristic, "score", {})
        return self._spread(sorted(cands, key=lambda b: (dist[b], score.get(b, 0.0), b)))

    def _open_distances(self, blocked: int, *, first_feasible: bool) -> dict[int, int]:
        """Shortest-path distances from ``blocked`` to its open (transitive) dependencies, by a
        search that never enters a placed brick: on a wall without holes every open dependency
        lies on open paths only, at the same distance. With ``first_feasible``, the search ends
        with the first ring that holds a feasible brick (the nearest candidates)."""
        ix = self._ix
        pos, order, deps = ix.pos, ix.order, ix.deps
        log = self._log
        assert log is not None  # (set by the first _sync, which every caller has run)
        seq, ready_at, k = log.seq, log.ready_at, self._k
        start = pos[blocked]
        dist = {blocked: 0}
        seen = {start}
        ring, d = [start], 0
        while ring:
            d += 1
            nxt: list[int] = []
            found = False
            for x in ring:
                for y in deps[x]:
                    if y not in seen and seq[y] >= k:
                        seen.add(y)
                        nxt.append(y)
                        dist[order[y]] = d
                        if ready_at[y] <= k:
                            found = True
            if found and first_feasible:
                break
            ring = nxt
        return dist

    def _spread(self, ranked: list[int]) -> int:
        """Several idle agents looking at the same candidates would all take the first one;
        each takes the one at its own rank among the UAVs (UAV ids are known to all), so
        they spread over different bricks."""
        return ranked[self._rank % len(ranked)]

    def _execute(self, b: int, kind: str) -> Execute:
        self._target = None
        self._target_kind = None
        self.decisions[kind] += 1
        return Execute(brick=b, kind=kind)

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
dependencies) is built once per :class:`~planner.assembly_graph.AssemblyGraph`, and what every
agent of a partition shares (its owners) once per partition.

An observation is any set of brick ids. One that also offers ``changes_since(earlier)``
(the bricks that appeared since ``earlier``, an earlier observation from the same source, or
``None`` when it cannot tell; e.g. :class:`vehicles.simulated.SiteSnapshot`) is applied as
that delta without a look at the rest of the wall; any other is compared with the previous one
(set differences, bricks that disappeared included).
"""

from __future__ import annotations

import random
from collections.abc import Collection, Mapping, Sequence, Set as AbstractSet
from dataclasses import dataclass
from types import MappingProxyType

import networkx as nx

from planner.assembly_graph import AssemblyGraph
from planner.errors import UnknownHeuristicError
from planner.heuristics import Heuristic, make_heuristic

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
        """The shared owners of a read-only assignment (a :class:`~planner.partition.Partition`'s),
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
        self._state = False  # the incremental view below is built at the first observation
        self._last: Collection[int] | None = None  # the observation the view is in sync with
        self._pending: list[int] = []  # bricks seen appear outside decide(), not yet counted as progress

    # -- the incremental view of C(t) and Ĉ_i(t) ---------------------------------------------
    def _build(self) -> None:
        """The view for an empty wall: Ĉ_i(∅) is every brick that does not (transitively)
        depend on one of r_i's own."""
        ix = self._ix
        n = ix.n
        self._obs = bytearray(n)  # in C(t)
        self._n_obs = 0
        self._miss_obs = ix.counters(ix.ndeps)  # dependencies not in C(t)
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
        order = ix.order
        self._premature = 0  # bricks in C(t) with a dependency missing from it
        self._unknown: frozenset[int] = frozenset()  # observed ids the graph does not know
        self._frontier = {order[i] for i in ix.roots}  # open, every dependency in C(t)
        ndeps = ix.ndeps
        self._safe = {order[i] for i in self._mine_pos if ndeps[i] == 0}
        self._risky = {order[i] for i in self._mine_pos if ndeps[i] and not miss_est[i]}
        self._open = {u: len(ps) for u, ps in self._owners.positions.items()}  # per owner: not in C(t)
        if len(self.owner) != n:  # owned ids the graph does not know count as open
            for b, u in self.owner.items():
                if b not in ix.pos:
                    self._open[u] = self._open.get(u, 0) + 1
        self._state = True

    def _sync(self, observed: Collection[int], now: float | None) -> None:
        """Bring the view in line with ``observed``; ``now`` (from :meth:`decide`) stamps the
        progress of the owners whose bricks appeared."""
        if not self._state:
            self._build()
        last = self._last
        if observed is last and not isinstance(observed, (set, list, dict)):  # the same immutable view
            added: Sequence[int] = ()
        else:
            delta = getattr(observed, "changes_since", None)
            ch = delta(last) if delta is not None and last is not None else None
            if ch is not None:
                added = ch
                self._add(ch)
            else:
                added = self._diff(observed)
        self._last = observed
        if self.takeover == "threshold":
            return
        if now is None:
            self._pending.extend(added)
            return
        progress, owner = self._last_progress, self.owner
        if self._pending:
            added = [*self._pending, *added]
            self._pending = []
        for b in added:
            if self._obs[self._ix.pos[b]]:  # (still) on the wall
                progress[owner[b]] = now

    def _diff(self, observed: Collection[int]) -> list[int]:
        """Sync with an observation that offers no delta: set differences with the view."""
        ix = self._ix
        pos, obs = ix.pos, self._obs
        added: list[int] = []
        unknown: list[int] = []
        known = 0
        for b in observed:
            i = pos.get(b)
            if i is None:
                unknown.append(b)
                continue
            known += 1
            if not obs[i]:
                added.append(b)
        self._unknown = frozenset(unknown) if unknown else frozenset()
        if self._n_obs + len(added) != known:  # some bricks disappeared from the observation
            order = ix.order
            gone = [i for i in range(ix.n) if obs[i] and order[i] not in observed]
            self._remove(gone)
            if self._pending:
                left = {order[i] for i in gone}
                self._pending = [b for b in self._pending if b not in left]
        self._add(added)
        return added

    def _add(self, bricks: Sequence[int]) -> None:
        """Bricks that appeared on the wall."""
        ix = self._ix
        pos, order, dependents = ix.pos, ix.order, ix.dependents
        obs, est, miss_obs, miss_est = self._obs, self._est, self._miss_obs, self._miss_est
        of, me = self._owners.of_pos, self.uav
        frontier, safe, risky, open_ = self._frontier, self._safe, self._risky, self._open
        for b in bricks:
            x = pos.get(b)
            if x is None or obs[x]:
                continue
            obs[x] = 1
            self._n_obs += 1
            open_[of[x]] -= 1
            if miss_obs[x]:
                self._premature += 1
            else:
                frontier.discard(b)
            if of[x] == me:
                safe.discard(b)
                risky.discard(b)
            for p in dependents[x]:
                m = miss_obs[p] - 1
                miss_obs[p] = m
                if m == 0:
                    if obs[p]:
                        self._premature -= 1
                    else:
                        bp = order[p]
                        frontier.add(bp)
                        if of[p] == me:
                            safe.add(bp)
                            risky.discard(bp)
            if not est[x]:  # Ĉ_i grows: x and what no longer waits on an open brick of r_i
                est[x] = 1
                stack = [x]
                while stack:
                    for p in dependents[stack.pop()]:
                        m = miss_est[p] - 1
                        miss_est[p] = m
                        if m == 0 and not est[p]:
                            if of[p] == me:
                                if miss_obs[p]:
                                    risky.add(order[p])
                            else:
                                est[p] = 1
                                stack.append(p)

    def _remove(self, gone: Sequence[int]) -> None:
        """Positions of bricks that disappeared from the observation (a lossy or reset view)."""
        ix = self._ix
        order, dependents = ix.order, ix.dependents
        obs, est, miss_obs, miss_est = self._obs, self._est, self._miss_obs, self._miss_est
        of, me = self._owners.of_pos, self.uav
        frontier, safe, risky = self._frontier, self._safe, self._risky
        for x in gone:
            b = order[x]
            obs[x] = 0
            self._n_obs -= 1
            self._open[of[x]] += 1
            if miss_obs[x]:
                self._premature -= 1
            else:
                frontier.add(b)
            for p in dependents[x]:
                m = miss_obs[p] + 1
                miss_obs[p] = m
                if m == 1:
                    if obs[p]:
                        self._premature += 1
                    else:
                        bp = order[p]
                        frontier.discard(bp)
                        if of[p] == me:
                            safe.discard(bp)
                            if not miss_est[p]:
                                risky.add(bp)
            own = of[x] == me
            if own or miss_est[x]:  # x leaves Ĉ_i, and what waited on it there
                est[x] = 0
                stack = [x]
                while stack:
                    for p in dependents[stack.pop()]:
                        m = miss_est[p] + 1
                        miss_est[p] = m
                        if m == 1:
                            if of[p] == me:
                                if not obs[p]:
                                    risky.discard(order[p])
                            elif est[p] and not obs[p]:
                                est[p] = 0
                                stack.append(p)
            if own:
                if not miss_obs[x]:
                    safe.add(b)
                elif not miss_est[x]:
                    risky.add(b)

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
        return not self._miss_obs[self._ix.pos[b]]

    def _in_obs(self, b: int) -> bool:
        i = self._ix.pos.get(b)
        return (self._obs[i] == 1) if i is not None else b in self._unknown

    def estimate(self, observed: Collection[int]) -> set[int]:
        """Ĉ_i(t) as Algorithm 3 computes it."""
        self._sync(observed, None)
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
        obs = observed if isinstance(observed, AbstractSet) else set(observed)
        if len(obs) >= len(self._all) and self._all <= obs:
            return Finished()
        self._sync(obs, now)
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
        cands = [b for b in self._frontier if self._may_take(b, now, extension=True)]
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
        self._sync(obs, None)
        return self._reallocation(blocked, now)

    def _reallocation(self, blocked: int, now: float) -> int | None:
        ix = self._ix
        if self._premature:  # a wall seen with holes: the open dependencies may lie behind placed ones
            dist = nx.single_source_shortest_path_length(self.graph.graph, blocked)
        else:
            dist = self._open_distances(blocked, first_feasible=self.takeover == "threshold")
        miss_obs, pos = self._miss_obs, ix.pos
        cands = [b for b in dist if b != blocked and not self._in_obs(b) and not miss_obs[pos[b]]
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
        obs, miss_obs = self._obs, self._miss_obs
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
                    if y not in seen and not obs[y]:
                        seen.add(y)
                        nxt.append(y)
                        dist[order[y]] = d
                        if not miss_obs[y]:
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

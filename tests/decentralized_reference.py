"""The communication-less agent as it was before it became incremental: every decision walks
the whole topological order (Ĉ_i), rebuilds S_i, R_i and the feasible set from the observed
set, and searches the whole graph for eq. 18. Kept verbatim as the reference the incremental
:class:`skymason.planner.decentralized.CommunicationlessAgent` must decide exactly like."""

from __future__ import annotations

import random
from collections.abc import Collection, Mapping

import networkx as nx

from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.decentralized import POLICIES, TAKEOVERS, Classification, Execute, Finished, Observe
from skymason.planner.errors import UnknownHeuristicError
from skymason.planner.heuristics import Heuristic, make_heuristic

__all__ = ["ReferenceAgent"]


class ReferenceAgent:
    """skymason 0.x's agent, as it was before it became incremental (kept verbatim)."""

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
        self.owner = dict(assignment)
        self.mine = frozenset(b for b, u in self.owner.items() if u == uav)
        self.threshold_s = threshold_s
        self.policy = policy
        self.rng = random.Random(f"{seed}/agent/{uav}")
        self.heuristic = (make_heuristic(heuristic, graph.structure, self.rng, graph)
                          if isinstance(heuristic, str) else heuristic)
        self._order = graph.topological_order()
        self._deps = graph.deps
        self._all = frozenset(self._deps)
        self._target: int | None = None  # risky brick under observation, or extension target
        self._target_kind: str | None = None
        self._since = 0.0
        self.decisions: dict[str, int] = {"safe": 0, "risky": 0, "reallocated": 0, "extension": 0}
        self.takeover = takeover
        self.liveness_s = liveness_s
        self.steal_min_open = steal_min_open
        self._seen: set[int] = set()
        self._last_progress: dict[int, float] = {u: 0.0 for u in set(self.owner.values())}

    # -- what the wall tells about the others (takeover="progress") ---------------------------
    def _observe_progress(self, obs: Collection[int], now: float) -> None:
        if len(obs) != len(self._seen):
            for b in obs:
                if b not in self._seen:
                    self._last_progress[self.owner[b]] = now
            self._seen = set(obs)

    def presumed_failed(self, uav: int, now: float) -> bool:
        """True if no brick of ``uav``'s subset has appeared for ``liveness_s`` seconds."""
        return now - self._last_progress.get(uav, 0.0) >= self.liveness_s

    def _may_take(self, b: int, obs: Collection[int], now: float, *, extension: bool) -> bool:
        if self.takeover == "threshold":
            return True
        j = self.owner[b]
        if j == self.uav or self.presumed_failed(j, now):
            return True
        return extension and sum(1 for x, u in self.owner.items() if u == j and x not in obs) >= self.steal_min_open

    # -- Algorithm 3, parts 1-2 -------------------------------------------------------------
    def _feasible(self, b: int, placed: Collection[int]) -> bool:
        return all(d in placed for d in self._deps[b])

    def estimate(self, observed: Collection[int]) -> set[int]:
        """Ĉ_i(t) as Algorithm 3 computes it."""
        est = set(observed)
        mine = self.mine
        deps = self._deps
        for b in self._order:
            if b not in est and b not in mine and all(d in est for d in deps[b]):
                est.add(b)
        return est

    def classify(self, observed: Collection[int]) -> Classification:
        """S_i, R_i, U_i (eq. 13-16) of the open own tasks, with Ĉ_i."""
        obs = set(observed)
        est = self.estimate(obs)
        own_open = [b for b in self.mine if b not in obs]
        safe = {b for b in own_open if self._feasible(b, obs)}
        risky = {b for b in own_open if b not in safe and self._feasible(b, est)}
        unf = set(own_open) - safe - risky
        return Classification(frozenset(est), frozenset(safe), frozenset(risky), frozenset(unf))

    # -- decision ---------------------------------------------------------------------------
    def decide(self, observed: Collection[int], now: float) -> Execute | Observe | Finished:
        """The next decision given the observed placed bricks at mission time ``now`` (s)."""
        obs = observed if isinstance(observed, (set, frozenset)) else set(observed)
        if len(obs) >= len(self._all) and self._all <= obs:
            return Finished()
        if self.takeover != "threshold":
            self._observe_progress(obs, now)
        if self._target is not None:
            d = self._observing(obs, now)
            if d is not None:
                return d
        c = self.classify(obs)
        if not c.safe and not c.risky:
            return self._extend(obs, now)
        best_safe = self.heuristic.choose(c.safe) if c.safe else None
        best_risky = self.heuristic.choose(c.risky) if c.risky else None
        choice = self._decision(best_safe, best_risky, obs)
        if choice == best_safe:
            return self._execute(choice, "safe")
        self._target, self._target_kind, self._since = choice, "risky", now
        return Observe(target=choice, since_s=now)

    def _decision(self, safe: int | None, risky: int | None, obs: Collection[int]) -> int:
        if safe is None or risky is None:
            return safe if risky is None else risky  # type: ignore[return-value]
        if self.policy == "cautious":
            return safe
        if self.policy == "unblocking":
            return risky if self._blocking(risky, obs) > self._blocking(safe, obs) else safe
        return safe if self.rng.random() < 0.5 else risky

    def _blocking(self, b: int, obs: Collection[int]) -> int:
        """How many open bricks of other UAVs depend (directly) on ``b``."""
        return sum(1 for p in self.graph.dependents[b] if p not in obs and self.owner.get(p) != self.uav)

    def _observing(self, obs: Collection[int], now: float) -> Execute | Observe | None:
        b, kind = self._target, self._target_kind
        assert b is not None
        if b in obs:  # someone placed it: choose again
            self._target = None
            return None
        if kind == "risky":
            if self._feasible(b, obs):
                return self._execute(b, "risky")
            if now - self._since < self.threshold_s:
                return Observe(target=b, since_s=self._since)
            safe = [x for x in self.mine if x not in obs and self._feasible(x, obs)]
            if safe:
                return self._execute(self.heuristic.choose(safe), "safe")
            r = self.shortest_path_reallocation(obs, b, now)
            if r is None:  # every candidate's owner still shows progress: keep observing
                return Observe(target=b, since_s=self._since)
            return self._execute(r, "reallocated")
        # extension: take the watched brick over if its owner did not place it in time
        if not self._feasible(b, obs):
            self._target = None
            return None
        if now - self._since < self.threshold_s:
            return Observe(target=b, since_s=self._since)
        return self._execute(b, "extension")

    def _extend(self, obs: Collection[int], now: float) -> Execute | Observe:
        cands = [b for b in self._all if b not in obs and self._feasible(b, obs)
                 and self._may_take(b, obs, now, extension=True)]
        if not cands:
            return Observe(target=None, since_s=now)
        # the brick its owner would place last: worst heuristic score
        score = getattr(self.heuristic, "score", None)
        order = sorted(cands, key=(lambda b: (-score[b], -b)) if score is not None else (lambda b: -b))
        target = order[0] if self.takeover == "threshold" else self._spread(order)
        self._target, self._target_kind, self._since = target, "extension", now
        return Observe(target=target, since_s=now)

    def shortest_path_reallocation(self, obs: Collection[int], blocked: int, now: float = 0.0) -> int | None:
        """b_reall (eq. 18): a feasible open brick among the dependencies of ``blocked``,
        the one closest to it by shortest path (ties by heuristic, then id). With
        ``takeover="progress"`` only bricks of presumed-failed owners qualify (``None`` if
        there is none yet)."""
        dist = nx.single_source_shortest_path_length(self.graph.graph, blocked)
        cands = [b for b in dist if b != blocked and b not in obs and self._feasible(b, obs)
                 and self._may_take(b, obs, now, extension=False)]
        if not cands:
            return None
        best = min(dist[b] for b in cands)
        if self.takeover == "threshold":
            return self.heuristic.choose([b for b in cands if dist[b] == best])
        score = getattr(self.heuristic, "score", {})
        return self._spread(sorted(cands, key=lambda b: (dist[b], score.get(b, 0.0), b)))

    def _spread(self, ranked: list[int]) -> int:
        """Several idle agents looking at the same candidates would all take the first one;
        each takes the one at its own rank among the UAVs (UAV ids are known to all), so
        they spread over different bricks."""
        others = sorted(set(self.owner.values()) | {self.uav})
        return ranked[others.index(self.uav) % len(ranked)]

    def _execute(self, b: int, kind: str) -> Execute:
        self._target = None
        self._target_kind = None
        self.decisions[kind] += 1
        return Execute(brick=b, kind=kind)

"""The centralized, communication-based planner (paper section IV, Algorithms 1 and 2).

A sans-IO state machine: it never reads a clock, sleeps or does I/O. The caller feeds it the
robots' messages with the current mission time and gets one reply per message
(:meth:`CentralizedPlanner.handle`), and calls :meth:`CentralizedPlanner.check` at
:meth:`CentralizedPlanner.next_deadline` for fault detection.

Task states (section III): *closed* (placed, the set C(t)), *assigned* (A(t)) and *open*
(O(t)). On a :class:`~skymason.planner.messages.TaskRequest` the planner classifies open tasks
(eq. 3):

- safe S(t) = open tasks whose dependencies are all closed (eq. 4);
- N(t) = open tasks whose dependencies are closed or assigned, minus S(t) (eq. 6);
- risky R(t, r) = the tasks of N(t) whose assigned dependencies are all believed done
  before robot r would be ready to place them (Algorithm 2).

Safe tasks are always preferred (cautious policy); among a class the heuristic chooses.
With ``risky=False`` only safe tasks are allocated.

Completion-time beliefs ct(r, b): a task assigned at t_a to a robot at p is believed ready
to place at t_a + until_place(p, b) and done one expected place later, or one expected
place after its last assigned dependency is done, whichever is later. A task still not
reported done ``fault_margin_s`` seconds after its belief marks its robot as failed: the
task is re-opened (a *re-allocation*). A task whose belief is unbounded (a dependency is
open: nobody is bringing it) is watched by its robot's voice instead: a robot neither heard
since it was due at the wall (``ready_s``) nor for ``silence_s`` seconds (at least
``fault_margin_s``) is presumed failed too. A robot holding a brick at the wall asks every ``wait_s`` and stays above
suspicion; one that crashed on the way can no longer block the bricks that need its brick.
With ``progress_aware`` (skymason's default; off in the paper's setting), a robot that
reports :class:`~skymason.planner.messages.Progress` (a grasp or release attempt, its arrival at the
wall) is not presumed failed by an overrun until it has also been silent for ``silence_s``:
on a lossy link every action takes longer than believed, and a live robot's brick fetched a
second time is a dropped brick. A robot marked failed that speaks again is taken
back, and so is a UAV reported lost whose link comes back; if the brick it carries was placed
meanwhile it is told :class:`Closed` and drops it.
"""

from __future__ import annotations

import math
import random
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.durations import DurationModel, slot_approach, stock_hover
from skymason.planner.errors import PlannerError
from skymason.planner.geometry import Ned
from skymason.planner.heuristics import Heuristic, choice_set, make_heuristic
from skymason.planner.messages import (
    Abandon, Ack, Closed, Dropped, Go, GoHome, Hold, Lost, PlaceCheck, Placed, Progress, Reply, RobotMessage, Task,
    TaskRequest, Wait,
)

if TYPE_CHECKING:
    from skymason.planner.structure import Structure

__all__ = ["CentralizedPlanner", "Assignment", "Reallocation", "PlannerStats"]


@dataclass(slots=True)
class Assignment:
    """A task in A(t): who holds it and what the planner believes about it (mission s)."""

    brick: int
    uav: int
    risky: bool
    assigned_s: float
    ready_s: float  # believed time the robot is at the slot, ready to place


@dataclass(frozen=True, slots=True)
class Reallocation:
    """A task taken from ``uav`` at ``t_s`` (``reason``: ``overrun``, ``lost`` or ``gave_up``)."""

    brick: int
    uav: int
    t_s: float
    reason: str


@dataclass(slots=True)
class PlannerStats:
    requests: int = 0
    safe_tasks: int = 0
    risky_tasks: int = 0
    waits: int = 0
    reallocations: int = 0
    dropped: int = 0
    reallocation_log: list[Reallocation] = field(default_factory=list)


class CentralizedPlanner:
    """Algorithms 1-2 over an :class:`AssemblyGraph`.

    ``heuristic`` is a name (``h0``..``h3`` or a registered one) or a :class:`Heuristic`;
    ``seed`` drives h0. ``wait_s`` is the retry delay of Wait/Hold replies, ``fault_margin_s``
    the overrun (seconds past the completion belief) after which a robot is presumed failed,
    ``silence_s`` the silence after which a robot whose task has an unbounded belief is.
    ``spacing_m`` (deconfliction, issue 10): among the candidates of a class, prefer a brick
    whose slot is at least that far (horizontally, metres) from every slot being worked on,
    so that UAVs rarely wait for each other's airspace; ``None`` (default) ignores geometry.
    With ``idle_s`` (a runtime that wakes idle robots at the next change that can give them
    work, :attr:`openings`, instead of having them poll), a robot told to :class:`Wait` is
    given the time until a risky task could open for it, at most ``idle_s``; without it
    (default), ``wait_s``: the robots ask again every ``wait_s``.
    ``queue_depth`` is how many slots being worked on within ``spacing_m`` a brick may have
    and still be given out (its UAV fetches meanwhile, then waits its turn). ``pads`` maps a
    UAV to its own pick pad (deconfliction): its trips are believed from there, not from the
    stock point.
    """

    def __init__(
        self,
        graph: AssemblyGraph,
        model: DurationModel,
        *,
        heuristic: str | Heuristic = "h3",
        risky: bool = True,
        wait_s: float = 1.0,
        fault_margin_s: float = 30.0,
        abandon_after_s: float = 10.0,
        silence_s: float = 30.0,
        progress_aware: bool = True,
        seed: int = 0,
        spacing_m: float | None = None,
        queue_depth: int = 2,
        idle_s: float | None = None,
        pads: Mapping[int, Ned] | None = None,
    ) -> None:
        self.graph = graph
        self.structure = graph.structure
        self.model = model
        self.rng = random.Random(seed)
        self.heuristic = (make_heuristic(heuristic, self.structure, self.rng, graph)
                          if isinstance(heuristic, str) else heuristic)
        self.risky_enabled = risky
        self.wait_s = wait_s
        self.fault_margin_s = fault_margin_s
        self.abandon_after_s = abandon_after_s
        self.silence_s = max(silence_s, fault_margin_s)
        self.progress_aware = progress_aware
        self.spacing_m = spacing_m
        self.queue_depth = queue_depth
        self.pads = dict(pads) if pads is not None else None
        self.idle_s = idle_s
        self._idle_s = wait_s if idle_s is None else idle_s
        self._orphaned_since: dict[tuple[int, int], float] = {}  # (uav, held brick) -> first seen orphaned
        self._last_heard: dict[int, float] = {}  # uav -> mission time of its last message
        self.stats = PlannerStats()
        self.closed: set[int] = set()
        self.assigned: dict[int, Assignment] = {}
        self.task_of: dict[int, int] = {}  # uav -> brick
        self.failed: set[int] = set()
        self.lost: set[int] = set()
        deps = graph.deps
        self._deps = deps
        self._dependents = graph.dependents
        self._missing_c = {b: len(d) for b, d in deps.items()}  # deps not closed
        self._missing_ca = dict(self._missing_c)  # deps neither closed nor assigned
        self._safe: set[int] = choice_set(self.heuristic, (b for b, n in self._missing_c.items() if n == 0))
        self._near: set[int] = set()
        self._place_s = model.expected_place_s
        self._pick_s = model.expected_pick_s
        self._legs = graph.derived(("place-legs", model), lambda: _place_legs(graph.structure, model))
        self._version = 0  # bumped on every change of C(t) or A(t)
        self.openings = 0  # bumped on every change that can give a waiting robot work: a placement, a release
        # fault detection, incrementally: every assigned brick's overdue time, recomputed only
        # for the bricks whose belief or robot's last word changed (``_stale``)
        self._overdue: dict[int, float] = {}
        self._stale: set[int] = set()
        # ct(r, b) of every assigned brick computed so far, kept until a change of b or of an
        # assigned brick it waits on (``_beliefs_changed``) makes it stale
        self._belief: dict[int, float] = {}
        self._held: dict[int, set[int]] = {}  # uav -> its assigned bricks
        self._idle: dict[int, tuple[Ned, float]] = {}  # uav told to wait -> (where it was, when)
        self._deferred_at = -math.inf  # when a task was last kept for a closer idle robot

    def resume(self, closed: Iterable[int], assigned: Mapping[int, tuple[int, float]] = {}, now: float = 0.0) -> None:
        """Start from a known state: ``closed`` bricks are on the wall, ``assigned`` maps a
        brick to ``(uav, ready_s)``, the believed time its robot is ready to place it.

        For resuming a mission (e.g. after a ground-station restart) and for tests.
        Raises :class:`PlannerError` if a closed or assigned brick's dependencies are not
        all closed (or closed/assigned for an assigned one).
        """
        if self.closed or self.assigned:
            raise PlannerError("resume() must be called on a fresh planner")
        todo = set(closed)
        for b in self.graph.topological_order():
            if b in todo:
                if self._missing_c[b]:
                    missing = [d for d in self._deps[b] if d not in self.closed]
                    raise PlannerError(f"cannot resume with brick {b} closed: it depends on open brick(s) {missing}")
                self._placed(0, b)
        for b, (uav, ready) in assigned.items():
            if b in self.closed or any(d not in self.closed and d not in self.assigned for d in self._deps[b]):
                raise PlannerError(f"cannot resume with brick {b} assigned: it is closed or depends on an open brick")
            self._assign(b, Assignment(b, uav, self._missing_c[b] > 0, now, ready))

    # -- queries ----------------------------------------------------------------------------
    @property
    def open(self) -> set[int]:
        """O(t): neither closed nor assigned."""
        return set(self._deps) - self.closed - set(self.assigned)

    @property
    def complete(self) -> bool:
        return len(self.closed) == len(self._deps)

    def safe_set(self) -> set[int]:
        """S(t) (eq. 4)."""
        return set(self._safe)

    def near_set(self) -> set[int]:
        """N(t) (eq. 6)."""
        return set(self._near)

    def done_belief(self, brick: int) -> float:
        """ct(r, b) for an assigned brick: believed completion time (mission s); ``inf``
        while one of its dependencies is open (nobody is bringing it)."""
        memo = self._belief
        return self._done(brick, memo)

    def _done(self, brick: int, memo: dict[int, float]) -> float:
        if brick in self.closed:
            return -math.inf
        if brick in memo:
            return memo[brick]
        a = self.assigned.get(brick)
        if a is None:
            return math.inf
        t = a.ready_s
        for d in self._deps[brick]:
            if d not in self.closed:
                t = max(t, self._done(d, memo))
        memo[brick] = t = t + self._place_s
        return t

    def risky_set(self, uav: int, position: Ned, now: float) -> set[int]:
        """R(t, r) (Algorithm 2) for robot ``uav`` at ``position``."""
        memo = self._belief
        return {b for b in self._near if self._risky_slack_s(b, position, now, memo, uav) <= 0}

    def _risky_slack_s(self, b: int, position: Ned, now: float, memo: dict[int, float], uav: int | None = None) -> float:
        """How long after a robot at ``position`` could place ``b`` the last of its open
        dependencies is believed done (negative: ``b`` is risky-feasible for it, R(t, r))."""
        t_plc = now + self._until_place(b, position, uav)
        if self.spacing_m is not None:  # deconflicted: its place waits for its zone to free
            t_plc = max([t_plc] + [self._done(a, memo) for a in self._zones()[b] if a in self.assigned])
        return max((self._done(d, memo) for d in self._deps[b] if d not in self.closed), default=-math.inf) - t_plc

    def _until_risky(self, position: Ned, now: float, uav: int | None = None) -> float:
        """How long until a near brick enters R(t, r) for a robot at ``position`` with nothing
        else changing (its dependencies' completion beliefs drawing close enough), capped at
        ``idle_s``; a change that can give work (a placement, a release) may come sooner."""
        memo = self._belief
        soonest = min((self._risky_slack_s(b, position, now, memo, uav) for b in self._near), default=self._idle_s)
        return max(min(soonest, self._idle_s), 1e-3)

    def _until_place(self, brick: int, position: Ned, uav: int | None = None) -> float:
        """``model.until_place_s`` (the same sum, term by term), with the legs that do not
        depend on where the robot is (stock -> safe point -> slot) computed once per graph.
        With ``pads`` (deconfliction: each UAV grasps at its own pad), robot ``uav``'s: from
        ``position`` to the hover point above its pad, the grasp, and on to the slot."""
        if self.pads is not None and uav in self.pads:
            pad = self.pads[uav].above(self.model.hover_m)
            return (self.model.flight_s(position, pad) + self._pick_s
                    + self.model.flight_s(pad, slot_approach(self.structure.brick(brick), self.model.approach_m)))
        hover, legs = self._legs
        f2, f3 = legs[brick]
        return self.model.flight_s(position, hover) + self._pick_s + f2 + f3

    # -- the protocol -----------------------------------------------------------------------
    def handle(self, msg: RobotMessage, now: float) -> Reply:
        """Process one robot message at mission time ``now`` (s) and return the reply."""
        self.check(now)
        if isinstance(msg, Lost):
            self._mark_failed(msg.uav, now, msg.reason)
            self.lost.add(msg.uav)
            return Ack()
        self._heard_from(msg.uav, now)
        if isinstance(msg, TaskRequest):
            return self._request(msg, now)
        if isinstance(msg, PlaceCheck):
            return self._place_check(msg, now)
        if isinstance(msg, Placed):
            if msg.brick in self.closed:
                # it found the slot filled by another UAV (its own brick fell): a drop
                self.stats.dropped += 1
                if self.task_of.get(msg.uav) == msg.brick:
                    del self.task_of[msg.uav]
                return Ack()
            self._placed(msg.uav, msg.brick)
            return Ack()
        if isinstance(msg, Progress):
            return Ack()
        if isinstance(msg, Dropped):
            self.stats.dropped += 1
            if self.task_of.get(msg.uav) == msg.brick:
                self._release(msg.brick)
            return Ack()
        raise PlannerError(f"unknown message {msg!r}")

    def _request(self, msg: TaskRequest, now: float) -> Reply:
        """Algorithm 1 (:meth:`_allocate`); with ``spacing_m``, a task goes to the idle robot
        that would place it soonest (:meth:`_closer_idle`)."""
        reply = self._allocate(msg, now)
        if isinstance(reply, Wait):
            self._idle[msg.uav] = (msg.position, now)
        else:
            self._idle.pop(msg.uav, None)
        return reply

    def _closer_idle(self, uav: int, brick: int, position: Ned, now: float) -> bool:
        """With ``spacing_m`` (deconfliction: a zone takes one UAV at a time, so it matters
        who): is another robot idle (told to wait within ``idle_s``, not failed) that would be
        ready to place ``brick`` more than 2 s sooner than ``uav`` at ``position``? Then
        ``uav`` is told to wait and the idle robots are woken (:attr:`openings`): the closer
        one asks, and gets it."""
        if self.spacing_m is None:
            return False
        mine = self._until_place(brick, position, uav)
        if self._deferred_at != now:  # once an instant: the woken robots ask now
            for w, (pos, t) in self._idle.items():
                if w != uav and w not in self.failed and now - t <= self._idle_s + 1e-9 \
                        and self._until_place(brick, pos, w) < mine - 2.0:
                    self.openings += 1
                    self._deferred_at = now
                    return True
        # a busy robot that will be free, near the wall, sooner than this one gets there (a
        # far UAV of a large fleet): this one stays where it is
        memo = self._belief
        at = self.structure.brick
        for w, a in self.task_of.items():
            if w != uav and w not in self.failed and self._heard_within(w, now):
                free = max(self._done(a, memo), now)
                if free + self._until_place(brick, at(a).pose.position, w) < now + mine - 2.0:
                    return True
        return False

    def _heard_within(self, uav: int, now: float) -> bool:
        """Has ``uav`` said something within ``silence_s`` (it is not presumed silent)?"""
        return now - self._last_heard.get(uav, -math.inf) <= self.silence_s

    def _allocate(self, msg: TaskRequest, now: float) -> Reply:
        """Algorithm 1."""
        self.stats.requests += 1
        uav = msg.uav
        if uav in self.task_of:
            # A robot asking again gives its task up (it was told Closed, or restarted).
            self._release(self.task_of[uav])
        if self.complete:
            return GoHome()
        if self._safe:
            spread = self._spread(self._safe, msg.position, now, uav)
            if not spread:  # every safe brick's air is queued for (spacing_m): wait for a zone to free
                self.stats.waits += 1
                return Wait(retry_after_s=max(self.wait_s, self._idle_s))
            b = self.heuristic.choose(spread)
            risky = False
        elif self.risky_enabled and self._near:
            risky_now = self.risky_set(uav, msg.position, now)
            r = self._spread(risky_now, msg.position, now, uav)
            if not r:
                self.stats.waits += 1
                if risky_now or not self.idle_s:  # risky bricks there, their air queued for: no 1 ms re-asks
                    return Wait(retry_after_s=max(self.wait_s, self._idle_s) if risky_now else self.wait_s)
                return Wait(retry_after_s=self._until_risky(msg.position, now, uav))
            b = self.heuristic.choose(r)
            risky = True
        else:
            self.stats.waits += 1
            return Wait(retry_after_s=self._idle_s)
        if self._closer_idle(uav, b, msg.position, now):
            self.stats.waits += 1
            return Wait(retry_after_s=max(self.wait_s, self._idle_s))
        ready = now + self._until_place(b, msg.position, uav)
        self._assign(b, Assignment(b, uav, risky, now, ready))
        if risky:
            self.stats.risky_tasks += 1
        else:
            self.stats.safe_tasks += 1
        return Task(brick=b, risky=risky, expected_done_s=self.done_belief(b))

    def _spread(self, candidates: set[int], position: Ned, now: float, uav: int | None = None) -> set[int]:
        """With ``spacing_m`` (deconfliction), the airspace is part of the allocation: a
        candidate's *zone* is every slot closer than ``spacing_m`` to its own (horizontally),
        where two UAVs cannot work at once. Candidates whose zone already has more than
        ``queue_depth`` bricks assigned are left out (another UAV queueing for the same air
        only gets in the others' way); of the rest, those whose place can start soonest:
        the later of when this robot could be there and when the zone frees (the last
        completion belief of the bricks assigned in it), within a second of the best. The
        heuristic chooses among them. Without ``spacing_m``, all the candidates."""
        if self.spacing_m is None or not self.assigned or not candidates:
            return candidates
        zones = self._zones()
        memo = self._belief
        scored: list[tuple[float, int]] = []
        for c in candidates:
            busy = [a for a in zones[c] if a in self.assigned]
            if len(busy) > self.queue_depth:
                continue
            free = max((self._done(a, memo) for a in busy), default=-math.inf)
            scored.append((max(now + self._until_place(c, position, uav), free), c))
        if not scored:
            return set()
        best = min(t for t, _ in scored)
        return {c for t, c in scored if t <= best + 1.0}

    def _zones(self) -> dict[int, tuple[int, ...]]:
        """Each brick's zone (``_spread``): the bricks whose slots are closer than
        ``spacing_m`` to its own horizontally, itself included; from a grid of ``spacing_m``
        cells, once per graph and spacing."""
        spacing = self.spacing_m
        assert spacing is not None
        structure = self.structure

        def build() -> dict[int, tuple[int, ...]]:
            cells: dict[tuple[int, int], list[tuple[int, Ned]]] = {}
            for br in structure.bricks:
                q = br.pose.position
                cells.setdefault((math.floor(q.north_m / spacing), math.floor(q.east_m / spacing)), []).append((br.id, q))
            out: dict[int, tuple[int, ...]] = {}
            for (cn, ce), members in cells.items():
                near = [m for dn in (-1, 0, 1) for de in (-1, 0, 1) for m in cells.get((cn + dn, ce + de), ())]
                for b, q in members:
                    out[b] = tuple(o for o, p in near if q.horizontal_distance_to(p) < spacing)
            return out

        return self.graph.derived(("zones", spacing), build)

    def _place_check(self, msg: PlaceCheck, now: float) -> Reply:
        b = msg.brick
        key = (msg.uav, b)
        if b in self.closed:
            self._orphaned_since.pop(key, None)
            return Closed()
        if self._missing_c[b] == 0:
            self._orphaned_since.pop(key, None)
            return Go()
        # a dependency nobody is bringing (its UAV was presumed failed and no free UAV took it):
        # holding on could wait forever, so after abandon_after_s the holder lets its brick go
        if any(d not in self.closed and d not in self.assigned for d in self._deps[b]):
            since = self._orphaned_since.setdefault(key, now)
            if now - since >= self.abandon_after_s:
                del self._orphaned_since[key]
                if self.task_of.get(msg.uav) == b:
                    self._release(b)
                return Abandon()
        else:
            self._orphaned_since.pop(key, None)
        return Hold(retry_after_s=self.wait_s)

    def _placed(self, uav: int, b: int) -> None:
        if b in self.closed:
            raise PlannerError(f"UAV {uav} reports brick {b} placed, but it was already closed")
        if self._missing_c[b] != 0:
            raise PlannerError(f"UAV {uav} reports brick {b} placed before its dependencies")
        was_assigned = b in self.assigned
        if was_assigned:
            a = self.assigned.pop(b)
            self._held[a.uav].discard(b)
            if self.task_of.get(a.uav) == b:
                del self.task_of[a.uav]
        if self.task_of.get(uav) == b:
            del self.task_of[uav]
        self._safe.discard(b)
        self._near.discard(b)
        self.closed.add(b)
        self._version += 1
        self.openings += 1
        self._beliefs_changed(b)
        for d in self._dependents[b]:
            self._missing_c[d] -= 1
            if not was_assigned:
                self._missing_ca[d] -= 1
            if d in self.closed or d in self.assigned:
                continue
            if self._missing_c[d] == 0:
                self._safe.add(d)
                self._near.discard(d)
            elif self._missing_ca[d] == 0:
                self._near.add(d)

    def _assign(self, b: int, a: Assignment) -> None:
        self._safe.discard(b)
        self._near.discard(b)
        self.assigned[b] = a
        self.task_of[a.uav] = b
        self._held.setdefault(a.uav, set()).add(b)
        self._version += 1
        self._beliefs_changed(b)
        for d in self._dependents[b]:
            self._missing_ca[d] -= 1
            if d not in self.closed and d not in self.assigned and self._missing_ca[d] == 0 and self._missing_c[d] > 0:
                self._near.add(d)

    def _release(self, b: int) -> None:
        """Move an assigned task back to O(t)."""
        a = self.assigned.pop(b, None)
        if a is None:
            return
        self._held[a.uav].discard(b)
        self._version += 1
        self.openings += 1
        self._beliefs_changed(b)
        if self.task_of.get(a.uav) == b:
            del self.task_of[a.uav]
        for d in self._dependents[b]:
            self._missing_ca[d] += 1
            self._near.discard(d)
        if self._missing_c[b] == 0:
            self._safe.add(b)
        elif self._missing_ca[b] == 0:
            self._near.add(b)

    def _heard_from(self, uav: int, now: float) -> None:
        self.lost.discard(uav)  # a UAV whose link came back rejoins the mission
        self.failed.discard(uav)
        self._last_heard[uav] = now
        held = self._held.get(uav)
        if held:
            self._stale.update(held)  # a silence deadline moved

    def _mark_failed(self, uav: int, now: float, reason: str) -> None:
        self.failed.add(uav)
        self._idle.pop(uav, None)
        b = self.task_of.get(uav)
        if b is not None:
            self._release(b)
            r = Reallocation(b, uav, now, reason)
            self.stats.reallocations += 1
            self.stats.reallocation_log.append(r)

    # -- fault detection --------------------------------------------------------------------
    def _overdue_at(self, b: int, memo: dict[int, float]) -> float:
        """When the robot of assigned brick ``b`` is presumed failed: its completion belief
        plus the margin; for an unbounded belief, the margin after the later of its
        readiness and its last message."""
        t = self._done(b, memo)
        a = self.assigned[b]
        if math.isinf(t):
            return max(a.ready_s, self._last_heard.get(a.uav, a.assigned_s)) + self.silence_s
        if self.progress_aware:
            return max(t + self.fault_margin_s, self._last_heard.get(a.uav, a.assigned_s) + self.silence_s)
        return t + self.fault_margin_s

    def _beliefs_changed(self, b: int) -> None:
        """``b`` was closed, assigned or released: its completion belief, and that of every
        assigned brick that waits on it through assigned bricks, must be recomputed."""
        assigned, dependents = self.assigned, self._dependents
        seen = {b}
        stack = [b]
        while stack:
            for p in dependents[stack.pop()]:
                if p in assigned and p not in seen:
                    seen.add(p)
                    stack.append(p)
        self._stale |= seen
        belief = self._belief
        for x in seen:
            belief.pop(x, None)

    def next_deadline(self) -> float | None:
        """The earliest mission time at which :meth:`check` may presume a robot failed."""
        if self._stale:
            memo = self._belief
            overdue, assigned = self._overdue, self.assigned
            for b in self._stale:
                if b in assigned:
                    overdue[b] = self._overdue_at(b, memo)
                else:
                    overdue.pop(b, None)
            self._stale.clear()
        t = min(self._overdue.values(), default=math.inf)
        return None if math.isinf(t) else t

    def check(self, now: float) -> list[Reallocation]:
        """Presume failed every robot whose task overran its belief by ``fault_margin_s``."""
        out: list[Reallocation] = []
        dl = self.next_deadline()
        if dl is None or dl > now:
            return out
        while self.assigned:
            memo = self._belief
            late = [a for b, a in self.assigned.items() if self._overdue_at(b, memo) <= now]
            if not late:
                break
            for a in late:
                before = self.stats.reallocations
                self._mark_failed(a.uav, now, "overrun")
                if self.stats.reallocations > before:
                    out.append(self.stats.reallocation_log[-1])
        return out


def _place_legs(structure: Structure, model: DurationModel) -> tuple[Ned, dict[int, tuple[float, float]]]:
    """The stock hover point, and per brick the flights stock hover -> safe point -> slot approach
    (seconds), as :meth:`DurationModel.until_place_s` adds them."""
    hover = stock_hover(structure, model.hover_m)
    legs = {}
    for b in structure.bricks:
        safe = structure.safe_point(b)
        legs[b.id] = (model.flight_s(hover, safe), model.flight_s(safe, slot_approach(b, model.approach_m)))
    return hover, legs

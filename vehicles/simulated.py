"""An in-process simulated vehicle and the simulated construction site.

:class:`SimulatedVehicle` is a first-class :class:`~skymason.vehicles.base.Vehicle` backend, not a
test hack: the mission runtime drives it exactly as it drives a MAVLink vehicle. It models

- kinematics: straight flights at ``cruise_speed_m_s`` (metres per second, 3-D distance), or
  timed by a measured :class:`~skymason.planner.flight_model.FlightModel` (``flight``);
- pick and place: ``pick_s`` / ``place_s`` seconds per attempt (descend, grip or release,
  climb), each failing with probability ``fail_prob`` drawn from a seeded generator;
- faults: a crash at mission time ``crash_at_s`` (permanent) and outages
  ``(start_s, duration_s)`` during which the vehicle is frozen (actions in progress are
  delayed by the overlap, as a UAV that stops and resumes). Like a MAVLink link, the vehicle
  raises :class:`~skymason.vehicles.base.VehicleLost` once it has been silent for ``link_timeout_s``
  (from its current action, or from :meth:`check_alive` when idle); an outage shorter than
  that goes unnoticed. With ``link_timeout_s=None`` (the paper's setting) nothing is
  detected at the link: a crashed vehicle's action just never ends.

:class:`SimulatedSite` is the physical wall they share: a slot holds one brick; a release over
a filled slot lets the brick fall (the mock autopilot's gripper contract). It records every placement, so tests can check that no brick is placed
twice or before its dependencies. Its ``airspace`` (a :class:`~skymason.planner.separation.SeparationMonitor`)
sees every vehicle's motion: each flight is a straight line at cruise speed from where the
vehicle is, a grasp or release is a hover where it is, a crash takes it out of the air, and
``land`` flies it back to where it started and lands it.

A vehicle given a :class:`StartUp` has a start-up of its own, as a MAVLink vehicle does (the
fault campaign's start-up scenarios, run through :func:`~skymason.mission.launch.launch`):
:meth:`~SimulatedVehicle.connect` takes ``ready_s`` and may never answer; :meth:`~SimulatedVehicle.start`
arms (from then on it may be airborne), climbs for ``takeoff_s`` and may be refused on the way.
"""

from __future__ import annotations

import math
import random
from collections.abc import Iterable, Iterator, Sequence, Set as AbstractSet
from dataclasses import dataclass
from typing import TypeVar

from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.durations import slot_approach
from skymason.planner.flight_model import FlightModel
from skymason.planner.geometry import Ned
from skymason.planner.separation import SeparationMonitor
from skymason.planner.structure import Brick, Structure
from skymason.vehicles.base import Health, Vehicle, VehicleError, VehicleLost
from skymason.vehicles.clock import Clock

__all__ = ["SimulatedSite", "SiteSnapshot", "SimulatedVehicle", "Placement", "Outage", "StartUp"]

_T = TypeVar("_T")


@dataclass(frozen=True, slots=True)
class Placement:
    brick: int
    uav: int
    t_s: float
    premature: bool  # placed before one of its dependencies (must never happen)


@dataclass(frozen=True, slots=True)
class Outage:
    """The vehicle is frozen from ``start_s`` for ``duration_s`` mission seconds."""

    start_s: float
    duration_s: float

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s


class SiteSnapshot(AbstractSet[int]):
    """The bricks on a :class:`SimulatedSite` at one instant: a read-only set of the first
    ``len(self)`` placements, taken in O(1) (no copy of the wall). Bricks are only ever added
    to a wall, so a snapshot never changes. :meth:`changes_since` gives what appeared since an
    earlier snapshot of the same wall, in placement order: an observer (the communication-less
    agent) updates its view from that delta. It iterates in placement order, and
    :attr:`observer_cache` is a dict shared by every snapshot of the wall (while its record is
    the same), where observers keep what they derive from the record, once for all of them."""

    __slots__ = ("_site", "_n", "_epoch", "_cache")

    def __init__(self, site: SimulatedSite, n: int, epoch: int, cache: dict[object, object]) -> None:
        self._site, self._n, self._epoch, self._cache = site, n, epoch, cache

    @property
    def observer_cache(self) -> dict[object, object]:
        return self._cache

    def __contains__(self, brick: object) -> bool:
        i = self._site._seq.get(brick)  # type: ignore[call-overload]
        return i is not None and i < self._n

    def __len__(self) -> int:
        return self._n

    def __iter__(self) -> Iterator[int]:
        return iter(self._site._log[:self._n])

    __hash__ = AbstractSet._hash

    @classmethod
    def _from_iterable(cls, it: Iterable[_T]) -> frozenset[_T]:  # s | t, s - t...: plain frozensets
        return frozenset(it)

    def changes_since(self, earlier: object) -> list[int] | None:
        """The bricks placed after ``earlier`` was taken and before this snapshot, or ``None``
        if ``earlier`` is not an earlier snapshot of the same wall."""
        if (type(earlier) is SiteSnapshot and earlier._site is self._site and earlier._epoch == self._epoch
                and earlier._n <= self._n):
            return self._site._log[earlier._n:self._n]
        return None

    def __repr__(self) -> str:
        return f"SiteSnapshot({sorted(self)})"


class SimulatedSite:
    """The simulated wall: which slots hold a brick, and the history of placements.

    ``placed`` maps a brick to its placement, in placement order; bricks are only added (by
    :meth:`try_place`, or written into ``placed`` before a mission starts, e.g. a resumed one).
    """

    def __init__(self, structure: Structure, graph: AssemblyGraph | None = None) -> None:
        self.structure = structure
        self.graph = graph or AssemblyGraph(structure)
        self.placed: dict[int, Placement] = {}
        self.airspace: SeparationMonitor | None = None
        self.rejected: list[tuple[int, int, float]] = []  # (brick, uav, t): slot already filled
        self._log: list[int] = []  # the bricks of ``placed`` in placement order
        self._seq: dict[int, int] = {}  # brick -> its index in _log
        self._epoch = 0  # bumped when _log is rebuilt from ``placed``
        self._observer_cache: dict[object, object] = {}  # what observers derive from _log (SiteSnapshot.observer_cache)

    def try_place(self, brick: int, uav: int, t_s: float) -> bool:
        """Put ``brick`` in its slot; ``False`` if the slot is already filled."""
        if brick in self.placed:
            self.rejected.append((brick, uav, t_s))
            return False
        premature = not self.graph.is_feasible(brick, self.placed)
        self._sync_log()
        self.placed[brick] = Placement(brick, uav, t_s, premature)
        self._seq[brick] = len(self._log)
        self._log.append(brick)
        return True

    def _sync_log(self) -> None:
        if len(self._log) != len(self.placed):  # ``placed`` was written directly
            self._log = list(self.placed)
            self._seq = {b: i for i, b in enumerate(self._log)}
            self._epoch += 1
            self._observer_cache = {}

    def placed_ids(self) -> SiteSnapshot:
        """The bricks on the wall now (a :class:`SiteSnapshot`: a set that costs nothing to take)."""
        self._sync_log()
        return SiteSnapshot(self, len(self._log), self._epoch, self._observer_cache)

    @property
    def complete(self) -> bool:
        return len(self.placed) == len(self.structure.bricks)


@dataclass(frozen=True)
class StartUp:
    """A simulated vehicle's start-up (module docstring); times in seconds."""

    ready_s: float = 0.0
    """From connecting to ready on the ground (heartbeat, home, pre-arm checks)."""
    never_answers: bool = False
    """It never becomes ready: :meth:`SimulatedVehicle.connect` raises VehicleLost after ``ready_s``."""
    takeoff_s: float = 0.0
    """From the arm command to the take-off climb's end."""
    takeoff_refused: bool = False
    """It arms and leaves the ground, and its take-off fails half-way (VehicleError): it is
    left in the air, armed, for whoever ends the start-up to bring down."""


class SimulatedVehicle(Vehicle):
    """A kinematic UAV with a failing gripper (see the module docstring)."""

    def __init__(
        self,
        uav_id: int,
        site: SimulatedSite,
        clock: Clock,
        *,
        start: Ned,
        rng: random.Random,
        cruise_speed_m_s: float = 2.0,
        pick_s: float = 4.2,
        place_s: float = 4.2,
        fail_prob: float = 0.25,
        approach_m: float = 1.0,
        crash_at_s: float | None = None,
        outages: Iterable[Outage] = (),
        link_timeout_s: float | None = 3.0,
        startup: StartUp | None = None,
        flight: FlightModel | None = None,
    ) -> None:
        self.uav_id = uav_id
        self.startup = startup
        self.may_be_airborne = startup is None  # (without a start-up model it is taken as flying from the start)
        self.site = site
        self.clock = clock
        self.rng = rng
        self.cruise_speed_m_s = cruise_speed_m_s
        self.pick_s = pick_s
        self.place_s = place_s
        self.fail_prob = fail_prob
        self.approach_m = approach_m
        self.crash_at_s = crash_at_s
        self.outages: Sequence[Outage] = sorted(outages, key=lambda o: o.start_s)
        self.link_timeout_s = link_timeout_s
        self.flight = flight
        self._faulty = crash_at_s is not None or bool(self.outages)
        self._position = start
        self._leg: tuple[float, Ned, float] | None = None  # a flight under way: (t0, from, t1) to _target
        self._target = start
        self._spawn = start
        self._airborne = False
        self._holding = False
        self._last_heard = 0.0

    # -- time with faults -------------------------------------------------------------------
    def _finish_time(self, start: float, duration: float) -> float:
        """When an action of ``duration`` s started at ``start`` ends, outages included."""
        cur, left = start, duration
        for o in self.outages:
            if o.end_s <= cur:
                continue
            if o.start_s >= cur + left:
                break
            left -= max(0.0, o.start_s - cur)
            cur = o.end_s
        return cur + left

    def _detection(self, start: float, end: float) -> tuple[float, str] | None:
        """The first time in [start, end) at which the link has been silent for
        ``link_timeout_s`` (a crash, or an outage longer than that), and why."""
        lt = self.link_timeout_s
        if lt is None or not self._faulty:
            return None
        found: list[tuple[float, str]] = []
        if self.crash_at_s is not None:
            found.append((max(start, self.crash_at_s + lt), f"no heartbeat for {lt:g} s (crashed at {self.crash_at_s:g} s)"))
        for o in self.outages:
            if o.start_s + lt < o.end_s and o.end_s > start:
                found.append((max(start, o.start_s + lt), f"no heartbeat for {lt:g} s (outage from {o.start_s:g} s)"))
        hits = [f for f in found if f[0] < end or f[0] == start]
        return min(hits) if hits else None

    async def _spend(self, duration: float) -> None:
        now = self.clock.now()
        if not self._faulty:  # the common case, kept short: Monte Carlo runs live here
            await self.clock.sleep(duration)
            self._last_heard = now + duration
            return
        end = self._finish_time(now, duration)
        crashes = self.crash_at_s is not None and self.crash_at_s < end
        if crashes:
            end = math.inf  # the action never ends
        det = self._detection(now, end)
        if det is not None:
            await self.clock.sleep_until(det[0])
            raise VehicleLost(self.uav_id, det[1])
        if crashes:  # no link-level detection (the paper's setting): only the planner's beliefs notice
            await self.clock.sleep(1e12)
        await self.clock.sleep_until(end)
        self._last_heard = end

    def _in_outage(self, t: float) -> bool:
        return any(o.start_s <= t < o.end_s for o in self.outages)

    def _silent(self, t: float) -> bool:
        return (self.crash_at_s is not None and t >= self.crash_at_s) or self._in_outage(t)

    async def check_alive(self) -> None:
        if not self._faulty:
            return
        now = self.clock.now()
        det = self._detection(now, now)
        if det is not None and det[0] <= now:
            raise VehicleLost(self.uav_id, det[1])

    # -- the Vehicle interface ----------------------------------------------------------------
    async def connect(self) -> None:
        """Ready on the ground after the :class:`StartUp`'s ``ready_s`` (VehicleLost if it never answers)."""
        su = self.startup
        if su is None:
            return
        await self.clock.sleep(su.ready_s)
        if su.never_answers:
            raise VehicleLost(self.uav_id, f"no heartbeat within {su.ready_s:g} s")

    async def start(self) -> None:
        su = self.startup
        if su is not None and not self._airborne:
            self.may_be_airborne = True  # armed: from now on it may leave the ground
            if su.takeoff_refused:
                await self.clock.sleep(su.takeoff_s / 2)
                self._take_off(self.position)
                raise VehicleError(self.uav_id, "take off rejected half-way (simulated start-up fault)")
            await self.clock.sleep(su.takeoff_s)
            self._take_off(self.position)
        await self.check_alive()

    def _take_off(self, here: Ned) -> None:
        """Out of the ground: in the air from now on (the site's watch is told)."""
        if self._airborne:
            return
        self._airborne = True
        air = self.site.airspace
        if air is not None:
            now = self.clock.now()
            air.place(self.uav_id, now, here)
            if self.crash_at_s is not None:
                air.remove_at(self.uav_id, self.crash_at_s)

    @property
    def airborne(self) -> bool:
        """Whether it has left the ground and not landed since (a crashed vehicle stays so)."""
        return self._airborne

    @property
    def position(self) -> Ned:
        """Where the vehicle is now (local NED metres): on the line of its flight, if it is
        flying (the same motion the airspace monitor is told)."""
        if self._leg is None:
            return self._position
        t0, a, t1 = self._leg
        now, b = self.clock.now(), self._target
        if now >= t1 or t1 <= t0:
            return b
        f = max(0.0, (now - t0) / (t1 - t0))
        return Ned(a.north_m + f * (b.north_m - a.north_m), a.east_m + f * (b.east_m - a.east_m),
                   a.down_m + f * (b.down_m - a.down_m))

    async def fly_to(self, target: Ned) -> None:
        """A straight line at cruise speed from where the vehicle is (mid-way through an
        earlier flight that a lost link interrupted, that one goes on until now); an outage
        on the way stretches the flight, along the same line."""
        now = self.clock.now()
        here = self.position
        self._position, self._leg = here, None
        duration = (self.flight.between_s(here, target) if self.flight is not None
                    else here.distance_to(target) / self.cruise_speed_m_s)
        end = self._finish_time(now, duration) if self._faulty else now + duration
        air = self.site.airspace
        self._take_off(here)  # the first flight takes off from the spawn point
        if air is not None:
            air.move(self.uav_id, now, target, end)
        self._leg, self._target = (now, here, end), target
        await self._spend(duration)
        self._position, self._leg = target, None

    async def pick(self, brick: Brick, stock: Ned) -> bool:
        await self._spend(self.pick_s)
        self._holding = self.rng.random() >= self.fail_prob
        return self._holding

    async def place(self, brick: Brick) -> bool:
        approach = slot_approach(brick, self.approach_m)
        if self.position != approach:
            await self.fly_to(approach)
        await self._spend(self.place_s)
        if self.rng.random() < self.fail_prob:
            return False  # still held
        if not self.site.try_place(brick.id, self.uav_id, self.clock.now()):
            self._holding = False  # released over a filled slot: the brick falls (as on the mock)
            return False
        self._holding = False
        return True

    async def drop(self) -> None:
        self._holding = False

    @property
    def home_point(self) -> Ned:
        """Where the vehicle started (and lands at the end)."""
        return self._spawn

    async def land(self) -> None:
        """Fly back to the spawn point and land there (out of the airspace). Unwatched (no
        ``site.airspace``), it is on the ground at once: nothing times the way home."""
        if not self._airborne:
            return
        if self.site.airspace is None:
            self._airborne = False
            return
        try:
            await self.fly_to(self._spawn)
        except VehicleLost:
            return
        self.site.airspace.remove(self.uav_id, self.clock.now())
        self._airborne = False

    async def land_here(self) -> None:
        """Straight down to the ground (the spawn point's height) and out of the airspace."""
        if not self._airborne:
            return
        if self.site.airspace is None:
            self._airborne = False
            return
        here = self.position
        try:
            await self.fly_to(Ned(here.north_m, here.east_m, self._spawn.down_m))
        except VehicleLost:
            return
        self.site.airspace.remove(self.uav_id, self.clock.now())
        self._airborne = False

    async def observe_site(self) -> SiteSnapshot:
        await self.check_alive()
        return self.site.placed_ids()

    async def health(self) -> Health:
        now = self.clock.now()
        alive = not self._silent(now)
        crashed = self.crash_at_s is not None and now >= self.crash_at_s
        return Health(self.uav_id, alive, not crashed, self.position, now if alive else self._last_heard,
                      None, self._holding)

"""The pick-and-place flow of paper Fig. 6, shared by both strategies.

``fetch`` flies to the stock and picks until a grasp succeeds; ``deliver`` flies to the safe
point and then asks a *gate* (the planner's answer in the centralized strategy, the observed
wall in the communication-less one) whether to place, hold, or drop; places are retried
until one succeeds. Time spent in actions counts as *active*, time spent holding or waiting
as *waiting* (:class:`~skymason.mission.metrics.UavStats`). Every action and wait is also recorded
in the UAV's timeline (flying, picking, placing, holding, waiting, lost), and every brick
placed leaves a :class:`~skymason.mission.metrics.Work` record of what it took (the hindsight bound
of :mod:`skymason.planner.bounds`).
"""

from __future__ import annotations

import contextlib
import enum
from collections.abc import Awaitable, Callable, Iterator, Set as AbstractSet

from skymason.planner.geometry import Ned
from skymason.planner.structure import Brick, Structure
from skymason.mission.events import EventLog
from skymason.mission.metrics import UavStats, Work
from skymason.vehicles.base import Vehicle, VehicleError, VehicleLost
from skymason.vehicles.clock import Clock
from skymason.vehicles.errors import VehicleGrounded

__all__ = ["Gate", "GateAnswer", "fetch", "deliver", "pick_and_place", "Delivery", "await_return", "with_recovery",
           "GripperGaveUp", "PlacementUnconfirmed", "MAX_UNCONFIRMED_PLACES"]


class GateAnswer(enum.Enum):
    GO = "go"
    HOLD = "hold"
    CLOSED = "closed"
    ABANDON = "abandon"  # let the brick go: what it waits for will not come


class Delivery(enum.Enum):
    PLACED = "placed"
    DROPPED = "dropped"
    ABANDONED = "abandoned"
    BRICK_LOST = "brick_lost"  # a failed release let the brick fall: fetch another one
    FOUND_PLACED = "found_placed"  # ...because the slot was already filled: the brick is on the wall
    UNCONFIRMED = "unconfirmed"  # released, but the site observation does not show it: fetch another one


MAX_VEHICLE_ERRORS = 10
"""A robot whose vehicle keeps failing actions although it answers gives up after this many."""


class GripperGaveUp(VehicleError):
    """Every one of ``max_attempts`` grasps (or releases) of one brick failed: the gripper is
    taken for broken (disabled, jammed, no brick at the stock). The robot retires: it tells the
    planner (its task is re-allocated) and goes home."""

class PlacementUnconfirmed(GripperGaveUp):
    """``--confirm-place`` and a placement the site observation cannot confirm: nothing
    observes the site, or :data:`MAX_UNCONFIRMED_PLACES` releases of one brick in a row did not
    show it on the wall. The robot retires as for :class:`GripperGaveUp`."""


MAX_UNCONFIRMED_PLACES = 5
"""Releases of one brick in a row that the site observation does not show before the UAV gives up."""
OBSERVE_TRIES = 3
"""Site observations tried after a release before the placement is taken as unconfirmable."""

Gate = Callable[[], Awaitable[tuple[GateAnswer, float]]]
"""Returns (answer, hold seconds)."""


@contextlib.contextmanager
def _span(stats: UavStats, clock: Clock, state: str, brick: int | None) -> Iterator[None]:
    t = clock.now()
    try:
        yield
    finally:
        stats.span(state, t, clock.now(), brick)


async def fetch(vehicle: Vehicle, structure: Structure, brick: Brick, clock: Clock, log: EventLog,
                stats: UavStats, hover_m: float = 2.0, max_attempts: int = 0) -> float:
    """Fly to the stock (the vehicle's own ``pick_pad`` where it has one) and pick ``brick``
    until a grasp succeeds; returns the seconds it took. After ``max_attempts`` failed grasps
    in a row (0: no cap) raises :class:`GripperGaveUp`."""
    t0 = clock.now()
    uav = vehicle.uav_id
    stock = vehicle.pick_pad or structure.stock
    try:
        with _span(stats, clock, "flying", brick.id):
            await vehicle.fly_to(stock.above(hover_m))
        attempt = 1
        while True:
            with _span(stats, clock, "picking", brick.id):
                ok = await vehicle.pick(brick, stock)
            stats.picks += 1
            if ok:
                log.emit(clock.now(), uav, "pick_ok", brick.id, attempt=attempt)
                break
            stats.pick_fails += 1
            log.emit(clock.now(), uav, "pick_fail", brick.id, attempt=attempt)
            if max_attempts and attempt >= max_attempts:
                _give_up(log, clock, uav, brick, f"{attempt} grasp attempts in a row failed")
            attempt += 1
        with _span(stats, clock, "flying", brick.id):
            await vehicle.fly_to(vehicle.wait_point(brick) or structure.safe_point(brick))
        log.emit(clock.now(), uav, "at_wall", brick.id)
    finally:
        stats.active_s += clock.now() - t0
    return clock.now() - t0


async def deliver(vehicle: Vehicle, brick: Brick, gate: Gate, clock: Clock, log: EventLog, stats: UavStats,
                  *, give_up: Callable[[float], bool] | None = None, fetch_s: float = 0.0,
                  max_attempts: int = 0, confirm: bool = False, away: Ned | None = None) -> Delivery:
    """At the wall with ``brick``: ask ``gate`` before each place attempt.

    ``GO`` places (retrying failed releases, asking the gate again before each retry),
    ``HOLD`` waits the given seconds, ``CLOSED`` drops the brick (its slot is filled).
    ``give_up(waited_s)`` may end a hold early (communication-less threshold): the brick is
    kept and ``ABANDONED`` returned. On ``PLACED``, a :class:`~skymason.mission.metrics.Work` record
    of ``fetch_s`` (the fetch that brought the brick) and the place attempts is kept. After
    ``max_attempts`` failed releases of a held brick (0: no cap) it drops the brick and raises
    :class:`GripperGaveUp`. With ``confirm``, a release is a placement only once the site
    observation shows the brick on the wall; else the brick counts as lost and another is
    fetched.

    ``away`` (local NED metres) is where a brick with nowhere to go is let go of: off the wall,
    e.g. the point where the vehicle waited. A release over the wall would let it fall into a
    neighbouring empty slot (the mock's gripper places a released brick in the nearest slot
    under it, as a real brick would fall). Without ``away``, the brick is let go of where the
    vehicle is.
    """
    uav = vehicle.uav_id
    attempt = 1

    async def let_go() -> None:
        if away is not None and vehicle.position != away:
            await vehicle.fly_to(away)
        await vehicle.drop()

    held_since: float | None = None
    placing_s = 0.0
    while True:
        answer, hold_s = await gate()
        if answer is GateAnswer.CLOSED or answer is GateAnswer.ABANDON:
            await let_go()
            stats.dropped += 1
            if answer is GateAnswer.CLOSED:
                log.emit(clock.now(), uav, "dropped", brick.id)
            else:
                log.emit(clock.now(), uav, "dropped", brick.id, reason="abandoned: a dependency has nobody bringing it")
            return Delivery.DROPPED
        if answer is GateAnswer.HOLD:
            now = clock.now()
            if held_since is None:
                held_since = now
                log.emit(now, uav, "hold", brick.id)
            if give_up is not None and give_up(now - held_since):
                return Delivery.ABANDONED
            await vehicle.check_alive()  # a UAV lost while it holds is noticed now, not at the next command
            with _span(stats, clock, "holding", brick.id):
                await clock.sleep(hold_s)
            stats.waiting_s += clock.now() - now
            continue
        held_since = None
        # written ahead of the gripper command: a process killed before the outcome is journaled
        # leaves a release that --resume reconciles with the site (mission/journal.py)
        log.emit(clock.now(), uav, "releasing", brick.id, attempt=attempt)
        t0 = clock.now()
        try:
            with _span(stats, clock, "placing", brick.id):
                ok = await vehicle.place(brick)
        finally:
            stats.active_s += clock.now() - t0
            placing_s += clock.now() - t0
        stats.places += 1
        if ok and confirm and brick.id not in await _observed(vehicle, brick, log, clock):
            # the gripper says released, the wall does not show it: nothing was held (a grasp
            # sensor that lied, an ACK that only says the actuator moved), or it fell
            stats.dropped += 1
            log.emit(clock.now(), uav, "dropped", brick.id, reason="place not confirmed by the site observation")
            return Delivery.UNCONFIRMED
        if ok:
            stats.placed_by[brick.id] = by = "site" if confirm else vehicle.confirmed_by
            log.emit(clock.now(), uav, "place_ok", brick.id, attempt=attempt, confirmed_by=by)
            stats.work.append(Work(brick.id, uav, fetch_s, placing_s, clock.now() - t0))
            return Delivery.PLACED
        stats.place_fails += 1
        log.emit(clock.now(), uav, "place_fail", brick.id, attempt=attempt)
        holding = (await vehicle.health()).holding_brick
        if max_attempts and attempt >= max_attempts and holding:
            await let_go()
            stats.dropped += 1
            log.emit(clock.now(), uav, "dropped", brick.id, reason="gripper gave up")
            _give_up(log, clock, uav, brick, f"{attempt} release attempts in a row failed")
        attempt += 1
        if not holding:
            stats.dropped += 1
            log.emit(clock.now(), uav, "dropped", brick.id, reason="fell on release")
            # a release over a filled slot lets the brick fall: is the slot filled? (e.g. a UAV
            # placed it and was lost before it could report it)
            if brick.id in await _seen(vehicle):
                stats.placed_by[brick.id] = "site"
                log.emit(clock.now(), uav, "found_placed", brick.id)
                return Delivery.FOUND_PLACED
            return Delivery.BRICK_LOST


async def _seen(vehicle: Vehicle) -> AbstractSet[int]:
    """What the vehicle sees on the wall; nothing if it has no construction sensing."""
    try:
        return await vehicle.observe_site()
    except VehicleLost:
        raise
    except VehicleError:
        return frozenset()


async def _observed(vehicle: Vehicle, brick: Brick, log: EventLog, clock: Clock) -> AbstractSet[int]:
    """What the site observation shows after a release that must be confirmed; tried
    :data:`OBSERVE_TRIES` times, then :class:`PlacementUnconfirmed` (nothing observes the site:
    no placement can ever be confirmed, so fetching the brick again would never end)."""
    for _ in range(OBSERVE_TRIES - 1):
        try:
            return await vehicle.observe_site()
        except VehicleLost:
            raise
        except VehicleError:
            continue
    try:
        return await vehicle.observe_site()
    except VehicleLost:
        raise
    except VehicleError as exc:
        why = f"--confirm-place, but nothing observes the site ({exc}): no placement can be confirmed"
        log.emit(clock.now(), vehicle.uav_id, "gave_up", brick.id, reason=why)
        raise PlacementUnconfirmed(vehicle.uav_id, f"{why} (brick {brick.id})") from None


def _give_up(log: EventLog, clock: Clock, uav: int, brick: Brick, why: str) -> None:
    log.emit(clock.now(), uav, "gave_up", brick.id, reason=why)
    raise GripperGaveUp(uav, f"gripper: {why} (brick {brick.id}); taken for broken")


async def pick_and_place(vehicle: Vehicle, structure: Structure, brick: Brick, gate: Gate, clock: Clock,
                         log: EventLog, stats: UavStats, hover_m: float = 2.0, *, max_attempts: int = 0,
                         confirm: bool = False) -> Delivery:
    """The whole macro-action: fetch, deliver; fetch again if a release let the brick fall.
    ``max_attempts`` caps the grasps, and the releases, of one brick (0: no cap); ``confirm``
    makes the site observation confirm each placement (and :class:`PlacementUnconfirmed` ends
    it after :data:`MAX_UNCONFIRMED_PLACES` unconfirmed releases in a row). After
    ``max_attempts`` bricks in a row that fell on release into this slot, the gripper is taken
    for broken (:class:`GripperGaveUp`): a release that never lands a brick would otherwise
    fetch brick after brick forever, busy and going nowhere."""
    unconfirmed = 0
    fell = 0
    while True:
        fetch_s = await fetch(vehicle, structure, brick, clock, log, stats, hover_m, max_attempts)
        outcome = await deliver(vehicle, brick, gate, clock, log, stats, fetch_s=fetch_s, max_attempts=max_attempts,
                                confirm=confirm, away=vehicle.wait_point(brick) or structure.safe_point(brick))
        if outcome is Delivery.UNCONFIRMED:
            unconfirmed += 1
            if unconfirmed >= MAX_UNCONFIRMED_PLACES:
                why = f"{unconfirmed} releases in a row not confirmed by the site observation"
                log.emit(clock.now(), vehicle.uav_id, "gave_up", brick.id, reason=why)
                raise PlacementUnconfirmed(vehicle.uav_id, f"{why} (brick {brick.id})")
        elif outcome is not Delivery.BRICK_LOST:
            return outcome
        else:
            fell += 1
            if max_attempts and fell >= max_attempts:
                _give_up(log, clock, vehicle.uav_id, brick, f"{fell} bricks in a row fell on release")


async def await_return(vehicle: Vehicle, clock: Clock, log: EventLog, stats: UavStats, *,
                       mission_done: Callable[[], bool], window_s: float, period_s: float = 1.0,
                       others_at_work: Callable[[], bool] = lambda: False) -> bool:
    """After :class:`VehicleLost`: wait for the vehicle to answer again (a radio drop-out or
    an outage, not a crash) for ``window_s`` seconds, and beyond that as long as
    ``others_at_work()`` (another UAV still works on the wall: a long outage, or two that
    overlap, still ends in a rejoin while there is work to rejoin). On its return, a brick it
    still holds is dropped (its task was re-allocated meanwhile) and ``True`` is returned;
    ``False`` if it stays silent, or once the mission is complete without it."""
    uav = vehicle.uav_id
    deadline = clock.now() + window_s
    while (clock.now() < deadline or others_at_work()) and not mission_done():
        await clock.sleep(period_s)
        h = await vehicle.health()
        if h.alive:
            log.emit(clock.now(), uav, "rejoined")
            if h.holding_brick:
                try:
                    await vehicle.drop()
                except VehicleError:
                    pass  # it will show again at the next action
                stats.dropped += 1
                log.emit(clock.now(), uav, "dropped", reason="held through a link loss")
            return True
    return False


async def _bring_home_if_it_returns(vehicle: Vehicle, clock: Clock, log: EventLog,
                                    mission_done: Callable[[], bool], period_s: float = 1.0,
                                    stats: UavStats | None = None) -> None:
    """A vehicle silent past the rejoin window whose airspace is still held for it
    (``vehicle.holds_air()``: deconfliction keeps the air of a UAV that may still be flying):
    watch for it to answer again, and then land it, so that the air it holds is given back
    and it is not left in the air. Returns at once for a vehicle that holds no air, and once
    the mission is done."""
    holds_air = getattr(vehicle, "holds_air", None)
    if holds_air is None:
        return
    while holds_air() and not mission_done():
        await clock.sleep(period_s)
        if (await vehicle.health()).alive:
            log.emit(clock.now(), vehicle.uav_id, "rejoined", reason="after the rejoin window: sent home")
            try:
                await vehicle.land()
                if stats is not None:
                    stats.landed = True
            except VehicleError:
                pass
            return


async def with_recovery(vehicle: Vehicle, life_cycle: Callable[[], Awaitable[UavStats]], clock: Clock, log: EventLog,
                        stats: UavStats, *, on_lost: Callable[[str], Awaitable[object]] | None = None,
                        mission_done: Callable[[], bool], window_s: float,
                        others_at_work: Callable[[], bool] = lambda: False) -> UavStats:
    """Run a robot's ``life_cycle`` until it returns. When its vehicle is lost (or keeps
    failing actions), ``on_lost("lost")`` tells whoever must know (the centralized planner),
    and the robot waits up to ``window_s`` seconds for the vehicle to answer again, then starts
    over; it ends lost for good after that, or after :data:`MAX_VEHICLE_ERRORS` errors. A
    :class:`GripperGaveUp` retires the robot at once (``on_lost("gave_up")``, then home); so
    does a vehicle its autopilot has disarmed in flight (:class:`~skymason.vehicles.errors.VehicleGrounded`,
    a failsafe landed it: ``grounded``, ``on_lost("lost")``; it is on the ground, landed, and
    the runtime gives its airspace back)."""
    errors = 0
    while True:
        try:
            return await life_cycle()
        except VehicleGrounded as exc:
            log.emit(clock.now(), vehicle.uav_id, "grounded", reason=str(exc))
            if on_lost is not None:
                await on_lost("lost")
            stats.lost = True
            stats.landed = True
            stats.finished_s = clock.now()
            return stats
        except GripperGaveUp:
            # the planner re-allocates its task; the UAV goes home and stays out
            if on_lost is not None:
                await on_lost("gave_up")
            try:
                await vehicle.land()
                stats.landed = True
            except VehicleError:
                pass
            stats.lost = True
            stats.finished_s = clock.now()
            return stats
        except VehicleError as exc:  # VehicleLost included
            lost_at = clock.now()
            log.emit(lost_at, vehicle.uav_id, "lost" if isinstance(exc, VehicleLost) else "vehicle_error",
                     reason=str(exc))
            if on_lost is not None:
                await on_lost("lost")
            errors += not isinstance(exc, VehicleLost)
            with _span(stats, clock, "lost", None):
                back = errors <= MAX_VEHICLE_ERRORS and await await_return(
                    vehicle, clock, log, stats, mission_done=mission_done, window_s=window_s,
                    others_at_work=others_at_work)
            if not back:
                if errors <= MAX_VEHICLE_ERRORS:
                    await _bring_home_if_it_returns(vehicle, clock, log, mission_done, stats=stats)
                stats.lost = True
                stats.finished_s = lost_at
                return stats

"""Run a mission: build the planner, the robots and (by default) simulated vehicles.

:func:`run_mission` is the asyncio entry point: it runs on whatever loop is running, so the
same code runs on a :class:`~skymason.mission.virtual_time.VirtualTimeLoop` (Monte Carlo, tests) and
on the wall clock against MAVLink vehicles (pass ``vehicles`` and a ``clock``).
:func:`simulate` is the synchronous convenience for simulated runs on virtual time.
"""

from __future__ import annotations

import asyncio
import functools
import logging
import math
import random
from collections.abc import Awaitable, Callable, Mapping, Sequence
from collections.abc import Set as AbstractSet
from typing import IO, TYPE_CHECKING, Any

from skymason.planner.bounds import hindsight_lower_bound
from skymason.planner.centralized import CentralizedPlanner
from skymason.planner.durations import slot_approach, stock_hover
from skymason.planner.geometry import Ned
from skymason.planner.airspace import AirspacePlan, AirspaceReservations
from skymason.planner.lanes import FLAG_M, LanePlan, slot_for_flag
from skymason.planner.separation import Separation, SeparationLoss, SeparationMonitor
from skymason.planner.structure import Structure
from skymason.mission.centralized_robot import run_centralized_robot
from skymason.mission.config import MissionConfig
from skymason.mission.deconflict import DeconflictedVehicle
from skymason.mission.lane_vehicle import LaneVehicle
from skymason.mission.events import EventLog
from skymason.mission.journal import Journal, Resumed, unresolved_releases
from skymason.mission.metrics import MissionResult, UavStats
from skymason.mission.planner_link import PlannerLink
from skymason.mission.prepared import Prepared, prepare
from skymason.mission.virtual_time import VirtualTimeLoop
from skymason.vehicles.base import Vehicle, VehicleError
from skymason.vehicles.clock import Clock
from skymason.vehicles.simulated import Outage, SimulatedSite, SimulatedVehicle

if TYPE_CHECKING:
    from skymason.mission.decentralized_robot import NoLink

__all__ = ["run_mission", "simulate", "Prepared", "prepare", "spawn_point", "GRACE_S", "reconcile_releases"]

logger = logging.getLogger(__name__)

GRACE_S = 30.0
"""Mission seconds the robots still out get, once the wall is complete, before being stopped."""

QUIET_EVENTS = frozenset({"wait", "hold", "mission_start", "airspace_wait"})
"""Events that are no sign of progress: a robot told to wait, or holding at the wall, asks
again every second forever if nothing else happens; a deconflicted UAV waiting for airspace
says so every 10 s (a UAV that was given airspace, ``airspace_grant``, made progress)."""


def longest_leg_m(prep: Prepared) -> float:
    """The longest straight flight of a pick-and-place on this structure, metres: stock to a
    brick's safe point or slot, and back (computed once per graph)."""
    def build() -> float:
        s, m = prep.structure, prep.model
        hover = stock_hover(s, m.hover_m)
        return max((max(hover.distance_to(s.safe_point(b)), hover.distance_to(slot_approach(b, m.approach_m)))
                    for b in s.bricks), default=0.0)

    return prep.graph.derived(("longest-leg-m", prep.model.hover_m, prep.model.approach_m), build)


def spawn_point(structure: Structure, uav: int, n: int) -> Ned:
    """Where simulated UAV ``uav`` (1..n) starts: on the ground 3 m behind the stock, 2 m apart."""
    st = structure.stock
    return Ned(st.north_m - 3.0, st.east_m + 2.0 * (uav - (n + 1) / 2.0), st.down_m)


def simulated_fleet(cfg: MissionConfig, prep: Prepared, clock: Clock,
                    log: EventLog | None = None) -> tuple[SimulatedSite, list[Vehicle]]:
    site = SimulatedSite(prep.structure, prep.graph)
    crash = {c.uav: c.at_s for c in cfg.crashes}
    outages: dict[int, list[Outage]] = {}
    for o in cfg.outages:
        outages.setdefault(o.uav, []).append(Outage(o.at_s, o.duration_s))
    plan = deconfliction_plan(cfg, prep, cfg.uavs, simulated_margin_m(cfg), SIMULATED_SLOT_S) if cfg.deconflict else None
    vehicles: list[Vehicle] = [
        SimulatedVehicle(
            k, site, clock, start=plan.spawn(k) if plan is not None else spawn_point(prep.structure, k, cfg.uavs),
            rng=random.Random(f"{cfg.seed}/vehicle/{k}"),
            cruise_speed_m_s=cfg.cruise_speed_m_s, pick_s=cfg.pick_s, place_s=cfg.place_s,
            fail_prob=cfg.fail_prob, approach_m=prep.model.approach_m, crash_at_s=crash.get(k), flight=cfg.flight_model,
            outages=outages.get(k, ()), link_timeout_s=cfg.link_timeout_s,
        )
        for k in range(1, cfg.uavs + 1)
    ]
    if plan is not None:
        vehicles = deconflicted(prep, vehicles, clock, log, plan, _site_camera(site, clock))
    return site, vehicles


SIMULATED_SLOT_S = 1.0
"""The communication-less turns' slot for simulated vehicles, mission seconds (the simulated
site camera has no lag)."""

MAVLINK_SLOT_S = 4.0
"""The communication-less turns' slot over MAVLink, mission seconds: a quarter of it outlasts
the lag of the vehicles' telemetry (which stands for the site camera)."""


def deconfliction_plan(cfg: MissionConfig, prep: Prepared, n: int, margin_m: float,
                       slot_s: float) -> AirspacePlan | LanePlan:
    """The site's deconfliction plan for ``n`` UAVs: the communication-less strategy's lanes
    and turns (:mod:`skymason.planner.lanes`; ``slot_s`` must outlast the lag of the UAVs' view of each
    other, and is made longer if half of it does not outlast their descent to the flag point:
    :func:`flag_descent_s`), else the centralized airspace plan (:mod:`skymason.planner.airspace`). Its pads and spawn
    points are where the vehicles pick and start."""
    sep = Separation(cfg.separation_m, cfg.separation_height_m)
    if cfg.strategy == "decentralized":
        return LanePlan(prep.structure, n, sep, approach_m=prep.model.approach_m, hover_m=prep.model.hover_m,
                        margin_m=margin_m, slot_s=slot_for_flag(slot_s, flag_descent_s(cfg)))
    return AirspacePlan(prep.structure, n, sep, margin_m=margin_m, approach_m=prep.model.approach_m,
                        hover_m=prep.model.hover_m)


def flag_descent_s(cfg: MissionConfig) -> float:
    """How long the UAVs take to go down the half metre from where they wait to their flag point
    (:data:`~skymason.planner.lanes.FLAG_M`), by the durations they fly: the measured flight model
    (acceleration and settling), else a straight line at cruise speed. The lanes' slot is made
    long enough for it (:func:`~skymason.planner.lanes.slot_for_flag`)."""
    if cfg.flight_model is not None:
        return cfg.flight_model.leg_s(0.0, FLAG_M)
    return FLAG_M / cfg.cruise_speed_m_s


def _site_camera(site: SimulatedSite, clock: Clock) -> Callable[[], dict[int, Ned]]:
    """Where the simulated UAVs in the air are now, as a camera over the site sees them."""
    def observe() -> dict[int, Ned]:
        return site.airspace.positions(clock.now()) if site.airspace is not None else {}

    return observe


def _telemetry_positions(vehicles: Sequence[Vehicle]) -> dict[int, Ned]:
    """Where the vehicles say they are (their position telemetry): the camera of MAVLink
    vehicles. A vehicle never heard from (one that did not answer when a mission was
    resumed) has no position: it is not seen anywhere, rather than at the site origin, where
    it would block the wall for ever."""
    out = {}
    for v in vehicles:
        known = getattr(v, "position_known", True)
        if known:
            out[v.uav_id] = v.position
    return out


def simulated_margin_m(cfg: MissionConfig) -> float:
    """The airspace margin of simulated vehicles: they fly their routes exactly (5 cm)."""
    return 0.05 if cfg.airspace_margin_m is None else cfg.airspace_margin_m


def vehicle_margin_m(cfg: MissionConfig) -> float:
    """The airspace margin of real (MAVLink) vehicles: arrival tolerance and tracking (1 m)."""
    return 1.0 if cfg.airspace_margin_m is None else cfg.airspace_margin_m


def deconflicted(prep: Prepared, vehicles: Sequence[Vehicle], clock: Clock, log: EventLog | None,
                 plan: AirspacePlan | LanePlan, observe: Callable[[], dict[int, Ned]],
                 camera: bool = True) -> list[Vehicle]:
    """``vehicles`` flying by ``plan``: in lanes and turns, seeing each other through
    ``observe`` (a site camera), or along routes granted by one set of airspace reservations
    with the plan's margin over the protected volumes. ``camera=False``: ``observe`` is only the
    vehicles' own telemetry (MAVLink), which cannot tell a silent UAV that fell from one still
    in the air (:meth:`~skymason.mission.deconflict.DeconflictedVehicle.contain`)."""
    if isinstance(plan, LanePlan):
        return [LaneVehicle(v, plan, clock, observe, log=log) for v in vehicles]
    reservations = AirspaceReservations(plan.separation, plan.margin_m)
    return [DeconflictedVehicle(v, plan, reservations, clock, approach_m=prep.model.approach_m,
                                hover_m=prep.model.hover_m, log=log, observe=observe if camera else None)
            for v in vehicles]


async def run_mission(
    cfg: MissionConfig,
    *,
    vehicles: Sequence[Vehicle] | None = None,
    clock: Clock | None = None,
    log: EventLog | None = None,
    prepared: Prepared | None = None,
    on_start: Callable[[Clock], object] | None = None,
    stop: asyncio.Event | None = None,
    journal: Journal | None = None,
    resumed: Resumed | None = None,
) -> MissionResult:
    """Run one mission to its end and return its metrics.

    ``journal`` records every event and timeline stretch durably as it happens
    (:mod:`skymason.mission.journal`); ``resumed`` (read from a journal) continues a mission that was
    cut short: its placed bricks stay placed, the mission clock goes on from the journal's
    last time, and the metrics cover the whole mission.

    Setting ``stop`` (e.g. on SIGINT/SIGTERM) ends it at once: no more work is handed out,
    the robots are stopped where they are, and the result says ``stopped``.

    Without ``vehicles``, a simulated fleet (seeded by ``cfg.seed``, with ``cfg``'s faults)
    is built. Vehicles must be numbered 1..N by ``uav_id``.
    """
    cfg.validate()
    prep = prepared or prepare(cfg)
    clock = clock or Clock()
    # a resumed mission goes on from its journal's last time (or later: a backend that started
    # the clock there already, so that its vehicles' timestamps do not jump)
    clock.start(max(resumed.last_t_s, clock.now() if clock._loop is not None else 0.0) if resumed is not None else 0.0)
    if on_start is not None:  # e.g. schedule a mock autopilot's faults in mission time
        on_start(clock)
    log = log if log is not None else EventLog()
    if journal is not None:
        log.listeners.append(journal.record)
    site = None
    monitor = None
    if vehicles is None:
        site, vehicles = simulated_fleet(cfg, prep, clock, log)
    elif cfg.deconflict and not any(isinstance(v, (DeconflictedVehicle, LaneVehicle)) for v in vehicles):
        # real vehicles: a margin for tracking and arrival tolerance, their telemetry for a camera
        given = list(vehicles)
        vehicles = deconflicted(prep, given, clock, log,
                                deconfliction_plan(cfg, prep, len(given), vehicle_margin_m(cfg), MAVLINK_SLOT_S),
                                lambda: _telemetry_positions(given), camera=False)
    # the watch is the communication-less lanes' camera; the centralized visits need none
    if site is not None and (cfg.watch_separation or (cfg.deconflict and cfg.strategy == "decentralized")):
        monitor = site.airspace = SeparationMonitor(Separation(cfg.separation_m, cfg.separation_height_m))

        def on_loss(loss: SeparationLoss) -> None:
            log.emit(clock.now(), loss.a, "separation_loss", other=loss.b, at_s=round(loss.start_s, 3),
                     distance_m=round(loss.distance_m, 3),
                     where=[round(loss.where.north_m, 2), round(loss.where.east_m, 2), round(loss.where.down_m, 2)])

        monitor.on_loss = on_loss
    if site is not None and resumed is not None:  # the simulated wall is as the journal left it
        from skymason.vehicles.simulated import Placement

        for b, (u, t) in resumed.placed.items():
            site.placed[b] = Placement(b, u or 0, t, False)
    ids = sorted(v.uav_id for v in vehicles)
    if ids != list(range(1, len(ids) + 1)):
        raise ValueError(f"vehicles must be numbered 1..N, got {ids}")
    n = len(vehicles)
    expected = prep.expected_lower_bound_s(n)
    limit = cfg.max_mission_s if cfg.max_mission_s is not None else 20.0 * expected + 600.0
    stats = {v.uav_id: UavStats(v.uav_id) for v in vehicles}
    if resumed is not None:  # the counters and timelines of the mission so far
        for k, old in resumed.stats.items():
            if k in stats:
                stats[k] = old
    for st in stats.values():
        st.on_span = journal.record_span if journal is not None else None
    # a wall may be partly built already (a resumed mission): start from what is seen on it
    # (the simulated wall was rebuilt from the journal: it is what it says)
    seen = await _initial_state(vehicles) if site is None else frozenset(site.placed)
    already = seen if seen is not None else frozenset()
    reconciled: dict[str, list[int]] = {"placed": [], "not_placed": [], "uncertain": []}
    if resumed is not None:
        reconciled = reconcile_releases(resumed.unresolved, seen, clock, log)
        settled: dict[str, Any] = {"releases": reconciled} if resumed.unresolved else {}
        already = frozenset(already | set(resumed.placed) | set(reconciled["placed"]))
        log.emit(clock.now(), None, "resumed", structure=prep.structure.name, uavs=n, strategy=cfg.strategy,
                 seed=cfg.seed, already_placed=sorted(already), run=resumed.runs, **settled)
    else:
        log.emit(0.0, None, "mission_start", structure=prep.structure.name, uavs=n, strategy=cfg.strategy,
                 seed=cfg.seed, already_placed=sorted(already))
    placed_ids: set[int] = set(already)
    n_bricks = len(prep.structure.bricks)
    wall_complete = asyncio.Event()

    last_progress = [clock.now()]
    last_brick = [clock.now()]  # the wall last grew

    def watch(rec: dict[str, Any]) -> None:  # the runtime, not a robot, notices that the wall is complete
        if rec["event"] not in QUIET_EVENTS:
            last_progress[0] = rec["t"]
        if rec["event"] in ("place_ok", "found_placed") and rec["brick"] not in placed_ids:
            last_brick[0] = rec["t"]
            placed_ids.add(rec["brick"])
            if len(placed_ids) == n_bricks:
                log.emit(rec["t"], None, "done")
                wall_complete.set()

    log.listeners.append(watch)
    if len(placed_ids) == n_bricks:
        if resumed is None or not any(r["event"] == "done" for r in resumed.records):
            log.emit(clock.now(), None, "done")
        wall_complete.set()

    def mission_done() -> bool:
        return len(placed_ids) == n_bricks

    reservations = next((v.reservations for v in vehicles if isinstance(v, DeconflictedVehicle)), None)
    pending: dict[int, asyncio.TimerHandle] = {}
    last_word: dict[int, float] = {}

    deconflicted_by_id = {v.uav_id: v for v in vehicles if isinstance(v, DeconflictedVehicle)}

    def release_if_silent(u: int, since: float) -> None:
        pending.pop(u, None)
        if last_word.get(u, -math.inf) <= since:
            deconflicted_by_id[u].contain()

    def release_later(rec: dict[str, Any]) -> None:
        """A UAV lost (its link silent, or presumed failed) keeps its airspace until the rejoin
        window has run out without a word from it: it may still be where it was granted. Then
        its airspace shrinks to where it was last known and the leg it was flying (an autopilot
        flies its last goto by itself), never less: silent is not gone, and it may come back
        (a long outage) where it was."""
        u = rec["uav"]
        if u is None:
            return
        if rec["event"] == "grounded":  # disarmed on the ground by its own failsafe: its air is free at once
            if u in deconflicted_by_id:
                deconflicted_by_id[u].reservations.release(u)
            return
        if rec["event"] in ("lost", "reallocated"):
            if u not in pending:
                pending[u] = clock.call_at(clock.now() + cfg.rejoin_window_s, release_if_silent, u, clock.now())
        elif rec["event"] != "separation_loss":
            last_word[u] = rec["t"]

    if reservations is not None:
        log.listeners.append(release_later)

    at_work = set(stats)  # the UAVs working on the wall: not lost, retired or gone home

    def track_at_work(rec: dict[str, Any]) -> None:
        u = rec["uav"]
        if u is None:
            return
        if rec["event"] in ("lost", "vehicle_error", "gave_up", "go_home", "grounded"):
            at_work.discard(u)
        elif rec["event"] == "rejoined" and not rec.get("reason"):
            at_work.add(u)

    def others_at_work(uav: int) -> bool:
        """Another UAV still works on the wall: a lost one waits on for its vehicle's return
        past the rejoin window (two outages that overlap still end in a rejoin)."""
        return bool(at_work - {uav})

    log.listeners.append(track_at_work)

    link: PlannerLink | NoLink
    if cfg.strategy == "centralized":
        planner = CentralizedPlanner(
            prep.graph, prep.model, heuristic=cfg.heuristic, risky=cfg.risky, wait_s=cfg.wait_s,
            fault_margin_s=cfg.fault_margin_s, seed=cfg.seed, progress_aware=cfg.progress_reports,
            spacing_m=Separation(cfg.separation_m, cfg.separation_height_m).horizontal_m if cfg.deconflict else None,
            idle_s=10.0 * cfg.wait_s if cfg.wake_on_change else None,
            pads={v.uav_id: v.pick_pad for v in vehicles if isinstance(v, DeconflictedVehicle)} or None,
        )
        if already:
            planner.resume(closed=already)
        link = PlannerLink(planner, clock, log, latency_s=cfg.link_latency_s, wake_on_change=cfg.wake_on_change)
        if cfg.progress_reports:
            log.listeners.append(link.on_event)
        coros = [run_centralized_robot(v, link, prep.structure, clock, log, stats[v.uav_id], hover_m=prep.model.hover_m,
                                       mission_done=mission_done, rejoin_window_s=cfg.rejoin_window_s,
                                       max_attempts=cfg.max_attempts, confirm_place=cfg.confirm_place,
                                       others_at_work=functools.partial(others_at_work, v.uav_id))
                 for v in vehicles]
    else:
        from skymason.mission.decentralized_robot import decentralized_coroutines

        coros, link = decentralized_coroutines(cfg, prep, vehicles, clock, log, stats, mission_done, others_at_work)

    end_reason = "complete"
    tasks = [asyncio.ensure_future(c) for c in coros]
    robots = asyncio.gather(*tasks)
    complete_wait = asyncio.ensure_future(wall_complete.wait())
    stop_wait = asyncio.ensure_future(stop.wait()) if stop is not None else None
    stalled = asyncio.Event()
    # one grasp or release attempt, or one flight and the attempt after it, makes no event until
    # it ends: never take a long one for a stall (on a wall kilometres long a leg takes minutes)
    attempt_s = max(cfg.pick_s, cfg.place_s)
    stall_s = max(cfg.stall_timeout_s, 2.0 * attempt_s, 2.0 * longest_leg_m(prep) / cfg.cruise_speed_m_s + attempt_s
                  ) if cfg.stall_timeout_s else 0.0

    # busy but going nowhere (a live-lock: flights, grasps and drops, and no brick stays on
    # the wall): the wall must grow within the time a brick can take at worst, every one of its
    # grasps and releases failing, plus the quiet stall's allowance
    wall_stall_s = 2.0 * stall_s + (cfg.max_attempts or 20) * (cfg.pick_s + cfg.place_s) if stall_s else 0.0
    stall_why: list[str] = []

    async def stall_watch() -> None:
        """End a mission that can no longer progress: no robot has done anything (a grasp, a
        flight's end, an assignment...) for ``cfg.stall_timeout_s``: every UAV crashed
        without its link saying so (``--link-timeout 0``), or all wait on each other; or the
        robots are busy and yet no brick was placed for ``wall_stall_s`` (a live-lock)."""
        while True:
            now = clock.now()
            quiet, barren = now - last_progress[0], now - last_brick[0]
            if quiet >= stall_s - 1e-6:  # (a clock in whole nanoseconds lands a hair short)
                stall_why.append(f"no UAV made progress for {stall_s:g} s (every UAV crashed, retired or unreachable)")
                stalled.set()
                return
            if barren >= wall_stall_s - 1e-6:
                stall_why.append(f"no brick was placed for {wall_stall_s:g} s although the UAVs were busy "
                                 "(every attempt failed, or they wait on each other)")
                stalled.set()
                return
            await clock.sleep(max(min(stall_s - quiet, wall_stall_s - barren), 1e-3))

    stall_task = asyncio.ensure_future(stall_watch()) if stall_s else None
    stall_wait = asyncio.ensure_future(stalled.wait())
    try:
        async with clock.fail_after(limit):
            first: list[asyncio.Future[Any]] = [robots, complete_wait, stall_wait]
            if stop_wait:
                first.append(stop_wait)
            await asyncio.wait(first, return_when=asyncio.FIRST_COMPLETED)
            if stop is not None and stop.is_set() and not wall_complete.is_set():
                end_reason = "stopped (SIGINT/SIGTERM)"
                log.emit(clock.now(), None, "stopped", reason=end_reason)
            elif stalled.is_set() and not wall_complete.is_set():
                end_reason = f"stalled: {stall_why[0]}"
                log.emit(clock.now(), None, "stalled", reason=end_reason)
            elif not robots.done():
                # the wall is complete: the robots still out have a grace period to be sent
                # home; one frozen in an outage or waiting for a lost link is then stopped
                await asyncio.wait([robots], timeout=clock.to_loop_seconds(GRACE_S))
            if robots.done():
                robots.result()  # a robot's unexpected error is the mission's
    except TimeoutError:
        end_reason = f"time limit {limit:.0f} s reached"
    finally:
        extra = [complete_wait, stall_wait] + ([stop_wait] if stop_wait else []) + ([stall_task] if stall_task else [])
        for fut in extra:
            fut.cancel()
        unfinished = [v for v, t in zip(vehicles, tasks) if not t.done()]
        for task in tasks:
            task.cancel()
        await asyncio.gather(*tasks, *extra, return_exceptions=True)
        await asyncio.gather(*(v.cancel_pending() for v in vehicles), return_exceptions=True)
        if robots.done() and not robots.cancelled():
            robots.exception()  # retrieved: the robots' own errors were raised above
        link.close()
    # a release cut short by the end (a stop, the time limit): its outcome from the site
    cut = unresolved_releases(log.records)
    if cut:
        at_end = reconcile_releases(cut, frozenset(site.placed) if site is not None else await _observed(vehicles, clock),
                                    clock, log, cut_by="the mission ended")
        reconciled["uncertain"] = sorted(set(reconciled["uncertain"]) | set(at_end["uncertain"]))
    end_s = clock.now()
    brought_down = await bring_down([v for v in vehicles if not stats[v.uav_id].landed], clock, log,
                                    f"the mission ended ({end_reason}) with it out")
    for v in unfinished:  # stopped at the end while silent: lost since its last sign of life
        st = stats[v.uav_id]
        if not st.lost:
            try:
                h = await v.health()
            except Exception:  # a health snapshot never raises; a broken adapter must not hide the result
                continue
            if not h.alive:
                st.silent_since(min(h.last_heard_s, end_s), end_s)

    log.listeners.remove(watch)
    log.listeners.remove(track_at_work)
    if reservations is not None:
        log.listeners.remove(release_later)
        for handle in pending.values():
            handle.cancel()
    if cfg.strategy == "centralized" and cfg.progress_reports:
        assert isinstance(link, PlannerLink)  # (the centralized strategy's)
        log.listeners.remove(link.on_event)
    done_at = ([r["t"] for r in resumed.records if r["event"] == "done"] if resumed is not None else []) + \
        [r["t"] for r in log.records if r["event"] == "done"]
    placed = len(placed_ids)
    work = {w.brick: (w.fetch_s, w.place_s, w.last_attempt_s) for st in stats.values() for w in st.work
            if w.brick not in already}
    complete = placed == n_bricks
    if not complete and end_reason == "complete":
        end_reason = "all UAVs lost" if all(s.lost for s in stats.values()) else "incomplete"
    zoned = cfg.deconflict and site is not None
    result = MissionResult(
        structure=prep.structure.name,
        strategy=cfg.strategy,
        uavs=n,
        bricks=len(prep.structure.bricks),
        placed=placed,
        complete=complete,
        makespan_s=done_at[0] if complete else None,
        lower_bound_s=hindsight_lower_bound(
            prep.graph, work, n, gated_on_reports=cfg.strategy == "centralized",
            # deconflicted simulated runs: the busiest work zone's releases one at a time (a
            # MAVLink release need not hover at the approach point for place_s)
            separation=Separation(cfg.separation_m, cfg.separation_height_m) if zoned else None,
            model=prep.model if zoned else None, transitions=not any(s.lost for s in stats.values())).bound_s,
        expected_lower_bound_s=expected,
        reallocations=link.reallocations + (resumed.reallocations if resumed is not None else 0),
        dropped_bricks=sum(s.dropped for s in stats.values()),
        per_uav=[stats[k] for k in sorted(stats)],
        seed=cfg.seed,
        end_reason=end_reason,
    )
    result.extra["deconflicted"] = cfg.deconflict
    if reconciled["uncertain"]:
        result.extra["uncertain_bricks"] = reconciled["uncertain"]
    result.extra["brought_down"] = brought_down
    if monitor is not None:
        monitor.close(clock.now())
        result.separation_losses = len(monitor.losses)
        result.min_separation_m = None if math.isinf(monitor.min_distance_m) else monitor.min_distance_m
    log.emit(clock.now(), None, "mission_end", complete=complete, reason=end_reason)
    if journal is not None:
        log.listeners.remove(journal.record)
    if site is not None:
        result.extra["premature_placements"] = sum(p.premature for p in site.placed.values())
        result.extra["releases_on_filled_slots"] = len(site.rejected)
    return result


async def bring_down(vehicles: Sequence[Vehicle], clock: Clock, log: EventLog, why: str,
                     timeout_s: float = GRACE_S) -> list[int]:
    """Bring home and down every vehicle of ``vehicles`` that answers (its robot did not:
    stopped, stalled, timed out, lost and back too late). Each goes its own way home first (a
    deconflicted vehicle's granted route), all at once; those that got no way home in
    ``timeout_s`` mission seconds (a deadlock of reservations may be why the mission
    stalled) try again one at a time, as the others' air is given back; the last resort is
    straight down where it is (``land_here`` of the vehicle inside the wrapper), never a
    straight flight home across the others. A silent vehicle is only told to land straight
    down where it is (it may hear it); only those that answered are logged (``go_home`` with
    ``reason``) and returned, by UAV id."""
    async def alive(v: Vehicle) -> bool:
        try:
            return (await v.health()).alive
        except Exception:  # a health snapshot never raises; a broken adapter must not stop the others
            return False

    async def attempt(how: Callable[[], Awaitable[None]]) -> bool:
        try:
            async with clock.fail_after(timeout_s):
                await how()
            return True
        except (TimeoutError, VehicleError):
            return False

    up = [v for v in vehicles if v.may_be_airborne]
    answering = [v for v in up if await alive(v)]
    for v in answering:
        log.emit(clock.now(), v.uav_id, "go_home", reason=why)
    silent = [v for v in up if v not in answering]
    done, _ = await asyncio.gather(asyncio.gather(*(attempt(v.land) for v in answering)),
                                   asyncio.gather(*(attempt(getattr(v, "inner", v).land_here) for v in silent)))
    for v, ok in zip(answering, done):
        if ok:
            continue
        inner = getattr(v, "inner", None)
        if inner is None:
            continue
        await v.cancel_pending()
        if not await attempt(v.land):
            logger.warning("UAV %d: no way home granted; landing straight down where it is", v.uav_id)
            await attempt(inner.land_here)
    return sorted(v.uav_id for v in answering)


async def _initial_state(vehicles: Sequence[Vehicle]) -> AbstractSet[int] | None:
    """The bricks already on the wall, as the first vehicle that can see it reports them
    (``None`` if none can: vehicles without construction sensing)."""
    for v in vehicles:
        try:
            return await v.observe_site()
        except VehicleError:
            continue
    return None


def reconcile_releases(unresolved: Mapping[int, tuple[int, float]], seen: AbstractSet[int] | None, clock: Clock,
                       log: EventLog, *, cut_by: str = "the mission's process died") -> dict[str, list[int]]:
    """Settle releases journaled (``releasing``) without their outcome, ``unresolved`` (brick
    -> (uav, mission seconds); :attr:`~skymason.mission.journal.Resumed.unresolved`: a killed
    process's), against ``seen``, the site as observed now: a brick the site shows was placed
    (``found_placed`` journaled, with the UAV that released it), one it does not show was not
    (it is fetched again). With nothing observing the site (``seen`` is ``None``) the bricks
    are *uncertain*: taken as not placed (never a wall reported that is not there), and named
    in a warning and in the summary (``uncertain_bricks``). Returns the bricks by outcome:
    ``placed``, ``not_placed``, ``uncertain``."""
    out: dict[str, list[int]] = {"placed": [], "not_placed": [], "uncertain": []}
    for b, (u, _) in sorted(unresolved.items()):
        if seen is None:
            out["uncertain"].append(b)
        elif b in seen:
            out["placed"].append(b)
            log.emit(clock.now(), u, "found_placed", b, reason=f"released as {cut_by}; the site shows it placed")
        else:
            out["not_placed"].append(b)
    if out["uncertain"]:
        logger.warning("brick(s) %s were being released as %s, and nothing observes the site: they count as "
                       "not placed; check the wall", ", ".join(map(str, out["uncertain"])), cut_by)
    return out


async def _observed(vehicles: Sequence[Vehicle], clock: Clock, timeout_s: float = 10.0) -> AbstractSet[int] | None:
    """:func:`_initial_state`, bounded by ``timeout_s`` mission seconds (``None``: no answer)."""
    try:
        async with clock.fail_after(timeout_s):
            return await _initial_state(vehicles)
    except TimeoutError:
        return None


def simulate(cfg: MissionConfig, *, loop: VirtualTimeLoop | None = None, events: IO[str] | None = None,
             log: EventLog | None = None, journal: Journal | None = None, resumed: Resumed | None = None,
             stop: asyncio.Event | None = None) -> MissionResult:
    """Run ``cfg`` on simulated vehicles and virtual time (milliseconds for a 300 s mission).
    Setting ``stop`` (e.g. from a signal handler on ``loop``) ends it as
    :func:`run_mission` says (``stopped``)."""
    own = loop is None
    lp = loop or VirtualTimeLoop()
    try:
        return lp.run_until_complete(run_mission(cfg, log=log if log is not None else EventLog(events),
                                                 journal=journal, resumed=resumed, stop=stop))
    finally:
        if own:
            lp.close()

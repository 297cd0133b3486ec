"""Start a mission and end it with nobody left in the air, whatever ends it.

:func:`launch` is the life of a mission around :func:`~skymason.mission.runner.run_mission`,
the same for every backend that has a start-up (MAVLink vehicles, and the fault campaign's
simulated ones with start-up faults):

1. *open* the fleet (a backend's ``open_fleet``: links, the site origin);
2. *on the ground*: connect every vehicle (``Vehicle.connect``: heartbeat, home, position,
   pre-arm checks; no arming) and check what the mission will rely on: the site observation
   (the communication-less strategy, ``--confirm-place``) and the grasp sensor
   (``--grasp sensor``). A refusal here arms nothing;
3. *take off*: every vehicle's ``start`` (arm, take off); mission time starts once all are up;
4. the mission (:func:`~skymason.mission.runner.run_mission`), which itself brings down, at its
   end, every vehicle its robot did not (:func:`~skymason.mission.runner.bring_down`).

Whatever ends steps 1-3 (a refusal, a vehicle that does not take off, ``stop`` set by
SIGINT/SIGTERM, an error) sends every vehicle that may have left the ground
(``Vehicle.may_be_airborne``) home, logs why (``setup_failed`` or ``stopped``, each vehicle
sent home a ``go_home``, then ``mission_end``) and gives the result (nothing placed by this
run) for the summary: in a :class:`MissionSetupError` for a refusal, returned for a stop.
An unexpected error, or a second signal, still sends them home before it is raised.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Awaitable, Callable, Sequence
from typing import TypeVar

from skymason.mission.config import MissionConfig
from skymason.mission.events import EventLog
from skymason.mission.journal import Journal, Resumed
from skymason.mission.metrics import MissionResult, UavStats
from skymason.mission.prepared import Prepared
from skymason.mission.runner import run_mission
from skymason.planner.errors import SkymasonError
from skymason.vehicles.base import Vehicle, VehicleError
from skymason.vehicles.clock import Clock

__all__ = ["launch", "MissionSetupError", "STOPPED_DURING_START_UP"]

logger = logging.getLogger(__name__)

T = TypeVar("T")

STOPPED_DURING_START_UP = "stopped (SIGINT/SIGTERM) during start-up"


class MissionSetupError(SkymasonError):
    """A vehicle could not be connected, checked, armed or taken off before the mission.
    ``result`` is what the mission came to (nothing flown; who was brought down), for the
    summary."""

    def __init__(self, message: str, result: MissionResult | None = None) -> None:
        super().__init__(message)
        self.result = result


async def _bring_home(vehicles: Sequence[Vehicle], clock: Clock, timeout_s: float = 10.0) -> None:
    """Every vehicle to a safe state: RETURN_TO_LAUNCH (best effort, ``timeout_s`` mission s)."""
    try:
        async with clock.fail_after(timeout_s):
            await asyncio.gather(*(v.land() for v in vehicles), return_exceptions=True)
    except TimeoutError:
        pass


async def _require_site_observation(vehicles: Sequence[Vehicle], who: str = "the communication-less strategy") -> None:
    """The communication-less strategy (and ``--confirm-place``) sees the wall through each
    vehicle (``observe_site``): a vehicle that cannot is a set-up error, said on the ground
    before anything is armed, not a UAV lost in the middle of the mission."""
    results = await asyncio.gather(*(v.observe_site() for v in vehicles), return_exceptions=True)
    blind = [(v, r) for v, r in zip(vehicles, results) if isinstance(r, BaseException)]
    if blind:
        ids = ", ".join(str(v.uav_id) for v, _ in blind)
        source = getattr(blind[0][0].site_source, "name", "no site source")
        raise MissionSetupError(
            f"{who} needs to observe the construction, but UAV(s) {ids} gave no site "
            f"state from their {source} ({blind[0][1]}): run a construction-state source that speaks the TUNNEL "
            "site protocol (vehicles/site_protocol.py; skymason's mock has one; a site process, 'skymason site', with "
            "run --site URL), plug in your own "
            "(vehicles/site_source.py, fly(site_source=...))"
            + (", or use --strategy centralized" if who.startswith("the communication-less") else ", or leave out --confirm-place")
            + "; nothing was armed")



def _raise_unexpected(results: Sequence[object]) -> None:
    """A result of a start-up step that is not a vehicle's refusal (a bug, a cancellation) is raised."""
    for r in results:
        if isinstance(r, BaseException) and not isinstance(r, (VehicleError, SkymasonError, OSError)):
            raise r


async def _require_grasp_source(vehicles: Sequence[Vehicle]) -> None:
    """``--grasp sensor``: each vehicle's grasp sensor must answer on the ground, before it is
    armed (:meth:`~skymason.vehicles.mavlink_actions.MavlinkActions.check_grasp_sensor`): a
    sensor found missing above the stock leaves a UAV there with nothing to go on."""
    results = await asyncio.gather(*(v.check_grasp_sensor() for v in vehicles), return_exceptions=True)
    _raise_unexpected(results)
    bad = [(v, r) for v, r in zip(vehicles, results) if isinstance(r, BaseException)]
    if bad:
        ids = ", ".join(str(v.uav_id) for v, _ in bad)
        raise MissionSetupError(f"--grasp sensor, but UAV(s) {ids} gave no grasp sensor report on the ground "
                                f"({bad[0][1]}); nothing was armed")


async def _not_flown(cfg: MissionConfig, prep: Prepared, vehicles: Sequence[Vehicle], clock: Clock,
                     log: EventLog, resumed: Resumed | None, reason: str, *, event: str) -> MissionResult:
    """A mission that ended during start-up: every vehicle that may have left the ground is
    sent home (RETURN_TO_LAUNCH, bounded), the event log says why (``event``, then
    ``mission_end``), and the result (nothing placed by this run) comes back for the summary."""
    t = resumed.last_t_s if resumed is not None else 0.0
    log.emit(t, None, event, reason=reason)
    up = [v for v in vehicles if v.may_be_airborne]
    for v in up:
        log.emit(t, v.uav_id, "go_home", reason="the mission ended during start-up")
    await _bring_home(up, clock)
    log.emit(t, None, "mission_end", complete=False, reason=reason)
    placed = len(resumed.placed) if resumed is not None else 0

    result = MissionResult(structure=prep.structure.name, strategy=cfg.strategy, uavs=cfg.uavs,
                           bricks=len(prep.structure.bricks), placed=placed, complete=False, makespan_s=None,
                           lower_bound_s=0.0, reallocations=0, dropped_bricks=0,
                           per_uav=[UavStats(k) for k in range(1, cfg.uavs + 1)], seed=cfg.seed, end_reason=reason,
                           expected_lower_bound_s=prep.expected_lower_bound_s(cfg.uavs))
    result.extra.update({"deconflicted": cfg.deconflict, "brought_down": sorted(v.uav_id for v in up),
                         "not_flown": True})
    return result


async def launch(cfg: MissionConfig, prep: Prepared, clock: Clock, log: EventLog,
                 open_fleet: Callable[[list[Vehicle]], Awaitable[T]], *, stop: asyncio.Event | None = None,
                 on_start: Callable[[Clock], object] | None = None, journal: Journal | None = None,
                 resumed: Resumed | None = None,
                 on_airborne: Callable[[Sequence[Vehicle]], object] | None = None) -> tuple[MissionResult, T]:
    """Open, check, take off and fly (module docstring); returns the result and what
    ``open_fleet`` returned. ``open_fleet(out)`` appends the vehicles to ``out`` as soon as
    they exist. ``on_airborne(vehicles)`` is told once every vehicle is up (e.g. the layout
    check). ``resumed``: a vehicle that does not answer is left out (its robot finds it
    lost) unless none does."""
    vehicles: list[Vehicle] = []
    try:
        start_up = asyncio.ensure_future(_start_up(cfg, open_fleet, resumed, vehicles, on_airborne))
        if stop is not None:
            stop_wait = asyncio.ensure_future(stop.wait())
            await asyncio.wait([start_up, stop_wait], return_when=asyncio.FIRST_COMPLETED)
            stop_wait.cancel()
            if not start_up.done():  # SIGINT/SIGTERM during start-up: nobody is left in the air
                start_up.cancel()
                await asyncio.gather(start_up, return_exceptions=True)
                result = await _not_flown(cfg, prep, vehicles, clock, log, resumed, STOPPED_DURING_START_UP,
                                          event="stopped")
                return result, None  # type: ignore[return-value]  # (nothing was opened to speak of)
        try:
            opened, failed = await start_up
        except (SkymasonError, OSError) as exc:
            why = exc if isinstance(exc, SkymasonError) else f"{exc.strerror or exc}"
            result = await _not_flown(cfg, prep, vehicles, clock, log, resumed, f"set-up failed: {why}",
                                      event="setup_failed")
            if isinstance(exc, MissionSetupError):
                exc.result = result
                raise
            raise MissionSetupError(str(why), result) from None
        result = await run_mission(cfg, vehicles=vehicles, clock=clock, log=log, prepared=prep, on_start=on_start,
                                   stop=stop, journal=journal, resumed=resumed)
        # (a stopped mission's vehicles are brought down by run_mission's own end, runner.bring_down:
        # a second RETURN_TO_LAUNCH here would send a vehicle landing its deconflicted way back up)
        if failed:
            result.extra["not_answering_on_resume"] = sorted(failed)
        return result, opened
    except BaseException:
        # an unexpected error, or a second signal: still nobody left in the air (bounded)
        await asyncio.shield(_bring_home([v for v in vehicles if v.may_be_airborne], clock))
        raise


async def _start_up(cfg: MissionConfig, open_fleet: Callable[[list[Vehicle]], Awaitable[T]], resumed: Resumed | None,
                    out: list[Vehicle], on_airborne: Callable[[Sequence[Vehicle]], object] | None,
                    ) -> tuple[T, set[int]]:
    """Steps 1-3 of the module docstring. Returns what ``open_fleet`` returned and the UAVs
    that did not answer (a resumed mission only)."""
    opened = await open_fleet(out)
    vehicles = list(out)
    # on the ground: every vehicle connected and ready; a vehicle that never answers is a
    # set-up error, not a mission event
    results = await asyncio.gather(*(v.connect() for v in vehicles), return_exceptions=True)
    _raise_unexpected(results)
    failed = {v.uav_id: r for v, r in zip(vehicles, results) if isinstance(r, BaseException)}
    if failed and (resumed is None or len(failed) == len(vehicles)):
        raise MissionSetupError("; ".join(f"{r}" for r in failed.values()))
    for k, r in failed.items():  # a resumed mission goes on without the UAVs lost meanwhile (their robots find them lost)
        logger.warning("UAV %d does not answer on resuming: %s", k, r)
    ready = [v for v in vehicles if v.uav_id not in failed]
    if cfg.strategy == "decentralized" or cfg.confirm_place:
        await _require_site_observation(ready, "the communication-less strategy" if cfg.strategy == "decentralized"
                                        else "--confirm-place")
    await _require_grasp_source(ready)
    # in the air: mission time starts once all are airborne
    results = await asyncio.gather(*(v.start() for v in ready), return_exceptions=True)
    _raise_unexpected(results)
    late = {v.uav_id: r for v, r in zip(ready, results) if isinstance(r, BaseException)}
    if late and (resumed is None or len(late) == len(ready)):
        raise MissionSetupError("; ".join(f"{r}" for r in late.values()))
    for k, r in late.items():
        logger.warning("UAV %d did not take off on resuming: %s", k, r)
        failed[k] = r
    if on_airborne is not None:
        on_airborne([v for v in vehicles if v.uav_id not in failed])
    return opened, set(failed)

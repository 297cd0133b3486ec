"""Fly a mission on MAVLink vehicles (pymavlink or MAVSDK adapter), or on a mock fleet.

``fly(cfg, urls, backend=...)`` connects UAV k (1..N) and runs the very same mission code as
the simulated backend, on a :class:`~skymason.vehicles.clock.Clock` scaled by ``speedup`` (1 for real
vehicles; K to match a mock or SITL running K times faster than real time).

Connection strings: one per UAV (``--connect`` repeated N times, UAV k on the k-th), or a
single pymavlink string shared by all N UAVs (demultiplexed by system id, e.g. a mock fleet in
shared-port mode or a telemetry radio network).

``demo(cfg, backend=...)`` starts an in-process mock fleet on free loopback ports with the
structure's site and flies the mission on it: the whole MAVLink path with one command.
"""

from __future__ import annotations

from collections.abc import Awaitable, Callable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import asyncio
import logging

from skymason.planner.airspace import AirspacePlan
from skymason.planner.lanes import LanePlan
from skymason.planner.separation import Separation
from skymason.mission.config import ConfigError, MissionConfig
from skymason.mission.events import EventLog
from skymason.mission.journal import Journal, Resumed
from skymason.mission.launch import MissionSetupError, launch
from skymason.mission.metrics import MissionResult
from skymason.mission.runner import MAVLINK_SLOT_S, Prepared, deconfliction_plan, prepare, vehicle_margin_m
from skymason.vehicles.base import Vehicle, VehicleError
from skymason.vehicles.clock import Clock
from skymason.vehicles.flight_profile import FlightProfile
from skymason.vehicles.geo import GeoOrigin
from skymason.vehicles.site_source import SiteSource

if TYPE_CHECKING:
    from skymason.mock_autopilot.fleet import MockFleet, SpawnLayout
    from skymason.mock_autopilot.site import Site
    from skymason.vehicles.mavlink_actions import MavlinkActions

__all__ = ["fly", "demo", "mock_fleet_for", "mock_layout", "MockLayout", "mock_faults", "BACKENDS", "MissionSetupError"]


BACKENDS = ("mavlink", "mavsdk")

logger = logging.getLogger(__name__)


async def _connect(backend: str, urls: Sequence[str], n: int, clock: Clock, site_bricks: list[int],
                   signing_key: bytes | str | None, closers: list[Callable[[], Awaitable[object]]],
                   profile: FlightProfile | None = None, allow_readdress: bool = False) -> list[MavlinkActions]:
    """The vehicles of ``urls``, not started (links opened, their closers appended).
    ``allow_readdress``: pymavlink links let a vehicle's address change after 3 s of silence
    (:class:`~skymason.vehicles.mavlink_link.MavlinkLink`; MAVSDK follows any address anyway)."""
    if backend == "mavlink":
        from skymason.vehicles.mavlink import MavlinkVehicle
        from skymason.vehicles.mavlink_link import MavlinkLink

        if len(urls) == 1 and n > 1:
            link = await MavlinkLink(urls[0], clock, signing_key=signing_key, allow_readdress=allow_readdress).open()
            closers.append(link.close)
            return [MavlinkVehicle(link, k, site_bricks=site_bricks, profile=profile) for k in range(1, n + 1)]
        vs: list[MavlinkActions] = []
        for k, url in enumerate(urls, start=1):
            link = await MavlinkLink(url, clock, signing_key=signing_key, allow_readdress=allow_readdress).open()
            closers.append(link.close)
            vs.append(MavlinkVehicle(link, k, site_bricks=site_bricks, profile=profile))
        return vs
    if backend == "mavsdk":
        from skymason.vehicles.mavsdk_vehicle import SIGNING_UNSUPPORTED, connect_mavsdk_fleet

        if signing_key is not None:
            raise ConfigError(SIGNING_UNSUPPORTED)

        shared = list(urls) * n if len(urls) == 1 else list(urls)  # one URL: all UAVs on it, by system id
        vs = list(await connect_mavsdk_fleet(shared, clock, site_bricks=site_bricks,
                                             **({"profile": profile} if profile is not None else {})))
        closers.extend(v.close for v in vs)
        return vs
    raise ConfigError(f"unknown backend {backend!r}; choose sim, {', '.join(BACKENDS)}")


def _check_signing(backend: str, signing_key: bytes | str | None) -> None:
    """A signing key the backend can use, said before anything starts (MAVSDK cannot sign)."""
    if signing_key is None:
        return
    if backend == "mavsdk":
        from skymason.vehicles.mavsdk_vehicle import SIGNING_UNSUPPORTED

        raise ConfigError(SIGNING_UNSUPPORTED)
    from skymason.vehicles.signing import SigningKeyError, parse_signing_key

    try:
        parse_signing_key(signing_key)
    except SigningKeyError as exc:
        raise ConfigError(f"--signing-key: {exc}") from None


LAYOUT_TOLERANCE_M = 1.0
"""How far (metres, horizontally) a deconflicted vehicle may take off from its plan's spawn point unremarked."""


def _check_layout(cfg: MissionConfig, prep: Prepared, vehicles: Sequence[Vehicle]) -> list[int]:
    """The UAVs that took off away from where the deconfliction plan starts them, warned
    about: the plan keeps each UAV's climbs and its pick pad clear of the others', so a fleet
    laid out otherwise (a mock started with ``--no-deconflict``, vehicles placed by hand) is
    not flying the plan, and its pick pads may be nowhere (every grasp then fails)."""
    plan = deconfliction_plan(cfg, prep, cfg.uavs, vehicle_margin_m(cfg), MAVLINK_SLOT_S)
    off = []
    for v in vehicles:
        want, at = plan.spawn(v.uav_id), v.position
        d = want.horizontal_distance_to(at)
        if d > LAYOUT_TOLERANCE_M:
            off.append(v.uav_id)
            logger.warning("UAV %d took off at N %.2f E %.2f, %.1f m from where the deconfliction plan starts it "
                           "(N %.2f E %.2f): the vehicles are not laid out by the plan, and its pick pads may not be "
                           "there (skymason mock-autopilot lays its vehicles and pads out by the plan unless given "
                           "--no-deconflict; with its --strategy, --separation-m, --airspace-margin-m as the mission's)",
                           v.uav_id, at.north_m, at.east_m, d, want.north_m, want.east_m)
    return off


async def fly(cfg: MissionConfig, urls: Sequence[str], *, backend: str = "mavlink", speedup: float = 1.0,
              log: EventLog | None = None, signing_key: bytes | str | None = None,
              on_start: Callable[[Clock], object] | None = None,
              profile: FlightProfile | None = None, origin: GeoOrigin | None = None,
              stop: asyncio.Event | None = None,
              site_source: Callable[[Vehicle], SiteSource] | None = None,
              journal: Journal | None = None, resumed: Resumed | None = None,
              allow_readdress: bool = False, site: str | None = None) -> MissionResult:
    """Run ``cfg`` on the vehicles behind ``urls`` (see the module docstring); ``profile``
    sets how the vehicles fly (heights, tolerances, the grasp source).

    Site observation (the communication-less strategy's only input): by default each vehicle
    asks over its own link with the TUNNEL site protocol; ``site_source(vehicle)`` gives each
    vehicle a :class:`~skymason.vehicles.site_source.SiteSource` of your own instead (a camera, a
    motion-capture system). It is tried once on the ground: no answer is a
    :class:`MissionSetupError`, not a lost UAV.

    ``site`` (``--site URL``, e.g. ``udpin:127.0.0.1:PORT``): a site process
    (:mod:`skymason.worksite.process`, ``skymason site``) decides the grasps by watching the
    vehicles; one link to it (:class:`~skymason.vehicles.site_link.SiteLink`, pymavlink for
    either backend) gives every vehicle its site observation and, with ``--grasp sensor``, its
    grasp sensor (NAMED_VALUE_INT ``GRASP<k>`` from the site's system id).

    Start-up (:func:`_start_up`): every vehicle is connected and checked on the ground (its
    own system id, the site observation where it is needed, the grasp
    sensor with ``--grasp sensor``) before the first one is armed; then all take off. Any
    end of start-up (a refusal, a vehicle that does not take off, ``stop``, an error) sends
    every vehicle that may have left the ground home, logs why (``setup_failed`` or
    ``stopped``, then ``mission_end``), and a :class:`MissionSetupError` carries the result
    for the summary. After the mission, the runtime brings down every vehicle its robot did
    not (:func:`~skymason.mission.runner.bring_down`).

    One site frame: every vehicle converts positions around the same geodetic site origin,
    ``origin`` (``--origin``), else the structure's (``origin`` in its file), else UAV 1's home
    position, read first and then given to the others (a vehicle's own home is where it was
    switched on, metres from the others').

    ``stop`` (set on SIGINT/SIGTERM by the CLI) ends the mission: no more work is handed out,
    and every vehicle is sent to a safe state (RETURN_TO_LAUNCH, which holds, returns and
    lands), bounded in time; the result (``stopped``) still comes back, with the event log."""
    cfg.validate()
    if not urls:
        raise ConfigError("a MAVLink backend needs --connect URL (one per UAV, or one shared)")
    if len(urls) not in (1, cfg.uavs):
        raise ConfigError(f"{len(urls)} connection strings for {cfg.uavs} UAVs: give one per UAV, or one shared")
    if cfg.crashes or cfg.outages:
        raise ConfigError("--crash/--outage are simulated faults; inject faults in the autopilot (mock: skymason mock-autopilot --crash)")
    _check_signing(backend, signing_key)
    if site is not None and site_source is not None:
        raise ConfigError("give the site observation once: a site process (--site) or a site_source of your own")
    prep = prepare(cfg)
    if cfg.strategy == "decentralized":
        prep.partition(cfg.partition, cfg.uavs)  # the offline plan: before any link is live
    clock = Clock(speedup)
    if resumed is not None:  # mission time goes on from the journal: no jump for the vehicles' timestamps
        clock.start(resumed.last_t_s)
    log = log if log is not None else EventLog()
    closers: list[Callable[[], Awaitable[object]]] = []

    async def open_fleet(out: list[Vehicle]) -> tuple[GeoOrigin, str]:
        return await _open_fleet(cfg, prep, backend, urls, clock, signing_key, closers, profile, origin, site_source,
                                 out, allow_readdress=allow_readdress, site=site)

    try:
        result, opened = await launch(
            cfg, prep, clock, log, open_fleet, stop=stop, on_start=on_start, journal=journal, resumed=resumed,
            on_airborne=(lambda up: _check_layout(cfg, prep, up)) if cfg.deconflict and resumed is None else None)
        if opened is None:  # stopped during start-up
            return result
        site_origin, origin_from = opened
        result.extra["site_origin"] = [site_origin.lat_deg, site_origin.lon_deg, site_origin.alt_m]
        result.extra["site_origin_from"] = origin_from
        return result
    finally:
        for close in reversed(closers):
            await close()


async def _open_fleet(cfg: MissionConfig, prep: Prepared, backend: str, urls: Sequence[str], clock: Clock,
                      signing_key: bytes | str | None, closers: list[Callable[[], Awaitable[object]]],
                      profile: FlightProfile | None, origin: GeoOrigin | None,
                      site_source: Callable[[Vehicle], SiteSource] | None, out: list[Vehicle], *,
                      allow_readdress: bool = False, site: str | None = None) -> tuple[GeoOrigin, str]:
    """Open every vehicle's link (``out`` receives the vehicles at once) and settle the site
    origin (module docstring of :func:`fly`): the option, the structure's, else UAV 1's home,
    read on the ground (UAV 1 connected first). Returns the origin and where it came from."""
    try:
        vehicles = await _connect(backend, urls, cfg.uavs, clock, [b.id for b in prep.structure.bricks], signing_key,
                                  closers, profile, allow_readdress=allow_readdress)
    except VehicleError as exc:
        raise MissionSetupError(str(exc)) from None
    out.extend(vehicles)
    if site_source is not None:
        for v in vehicles:
            v.site_source = site_source(v)
    if site is not None:
        await _plug_site(site, clock, prep, vehicles, closers)
    origin_from = "option"
    if origin is None and prep.structure.geo_origin is not None:
        origin, origin_from = GeoOrigin(*prep.structure.geo_origin), "structure"
    if origin is None:  # UAV 1 reads its home; that is everybody's site origin
        try:
            await vehicles[0].connect()
        except VehicleError as exc:
            raise MissionSetupError(str(exc)) from None
        origin, origin_from = vehicles[0].origin, "UAV 1 home"
        assert origin is not None  # connect() read UAV 1's home position
        logger.warning("no site origin given (--origin, or origin: in the structure file): UAV 1's home %.7f,%.7f,%g "
                       "is the site frame, which is right only if UAV 1 was switched on at the site origin",
                       origin.lat_deg, origin.lon_deg, origin.alt_m)
    for v in vehicles:
        v.origin = origin
    return origin, origin_from


async def _plug_site(url: str, clock: Clock, prep: Prepared, vehicles: Sequence[MavlinkActions],
                     closers: list[Callable[[], Awaitable[object]]]) -> None:
    """One link to the site process at ``url``: every vehicle's site source and grasp sensor."""
    from skymason.vehicles.mavlink_link import LinkError
    from skymason.vehicles.site_link import SiteLink

    first = vehicles[0]
    link = SiteLink(url, clock, site_bricks=[b.id for b in prep.structure.bricks], ack_timeout_s=first.ack_timeout_s,
                    link_timeout_s=first.link_timeout_s)
    try:
        await link.open()
    except LinkError as exc:
        raise MissionSetupError(f"--site: {exc}") from None
    closers.append(link.close)
    for v in vehicles:
        v.site_source = link.site_source(v.uav_id)
        v.grasp_sensor = link.grasp_sensor(v.uav_id)


@dataclass(frozen=True)
class MockLayout:
    """Where a mock fleet's vehicles start and what its site holds, for one mission (:func:`mock_layout`)."""

    site: Site
    """The structure's site; deconflicted, with the plan's pick pads."""
    spawn: SpawnLayout
    """UAV k's spawn point (1..N): the plan's ``spawn(k)``, else a line behind the stock."""
    plan: AirspacePlan | LanePlan | None
    """The deconfliction plan the mission flies by (``None``: not deconflicted)."""

    def describe(self) -> str:
        """One line: which layout this is (the plan's kind, its margin), for a start-up banner."""
        if self.plan is None:
            return "not deconflicted: spawn points on a line behind the stock, picks at the stock point"
        kind = "lanes and turns (communication-less)" if isinstance(self.plan, LanePlan) else "airspace plan (centralized)"
        sep = self.plan.separation
        return (f"deconflicted, {kind} for {self.plan.n} UAVs: separation {sep.radius_m:g} m x {sep.height_m:g} m, "
                f"margin {self.plan.margin_m:g} m")


def mock_layout(cfg: MissionConfig, prep: Prepared) -> MockLayout:
    """The site and spawn points of a mock fleet that ``cfg``'s mission flies over MAVLink:
    deconflicted (``cfg.deconflict``), the pick pads and spawn points of the very plan
    :func:`~skymason.mission.runner.run_mission` flies MAVLink vehicles by
    (:func:`~skymason.mission.runner.deconfliction_plan` with :func:`~skymason.mission.runner.vehicle_margin_m`
    and :data:`~skymason.mission.runner.MAVLINK_SLOT_S`: the airspace plan, or the
    communication-less strategy's lanes); else the structure's site as it is and the UAVs on a
    line behind the stock (:func:`~skymason.mission.runner.spawn_point`'s rule). Shared by the
    in-process mock (:func:`mock_fleet_for`, ``skymason demo``) and the standalone one
    (``skymason mock-autopilot``)."""
    from skymason.mock_autopilot.fleet import SpawnLayout
    from skymason.mock_autopilot.site import site_from_structure

    if not cfg.deconflict:
        st = prep.structure.stock
        return MockLayout(site_from_structure(prep.structure),
                          SpawnLayout.behind_stock((st.north_m, st.east_m, st.down_m), cfg.uavs), None)
    plan = deconfliction_plan(cfg, prep, cfg.uavs, vehicle_margin_m(cfg), MAVLINK_SLOT_S)
    return MockLayout(site_from_structure(prep.structure, plan.pads),
                      SpawnLayout.at([plan.spawn(k).as_tuple() for k in range(1, cfg.uavs + 1)]), plan)


def mock_fleet_for(cfg: MissionConfig, prep: Prepared, *, speedup: float, autopilot: str = "px4",
                   packet_loss_pct: float = 0.0, max_wall_rate_hz: float = 200.0, mock_profile: str = "default",
                   signing_key: bytes | str | None = None) -> MockFleet:
    """The (unstarted) mock fleet of ``cfg``: its structure's site, UAV count, p, seed and
    separation volume, on free loopback ports, laid out by :func:`mock_layout` (deconflicted:
    the plan's pick pads, each vehicle spawned where the plan starts it)."""
    from skymason.mock_autopilot.fleet import MockFleet

    layout = mock_layout(cfg, prep)
    return MockFleet(n=cfg.uavs, site=layout.site, autopilot=autopilot, speedup=speedup,
                     fail_prob=cfg.fail_prob, seed=cfg.seed,
                     separation=Separation(cfg.separation_m, cfg.separation_height_m),
                     spawn=layout.spawn,
                     packet_loss_pct=packet_loss_pct, horizontal_speed_m_s=cfg.cruise_speed_m_s,
                     max_wall_rate_hz=max_wall_rate_hz, profile=mock_profile, signing_key=signing_key)


def mock_faults(cfg: MissionConfig, fleet: Any) -> Callable[[Clock], None]:
    """``on_start`` for :func:`fly`: ``cfg``'s crashes and outages done by the mock, at their
    *mission* times (the mission clock starts once every UAV is airborne)."""
    def inject(clock: Clock) -> None:
        for c in cfg.crashes:
            clock.call_at(c.at_s, fleet.crash, c.uav)
        for o in cfg.outages:
            clock.call_at(o.at_s, fleet.outage, o.uav, o.duration_s)

    return inject


async def demo(cfg: MissionConfig, *, backend: str = "mavlink", speedup: float = 20.0, autopilot: str = "px4",
               log: EventLog | None = None, packet_loss_pct: float = 0.0,
               max_wall_rate_hz: float = 200.0, mock_profile: str = "default",
               profile: FlightProfile | None = None, stop: asyncio.Event | None = None,
               signing_key: bytes | str | None = None) -> tuple[MissionResult, dict[str, Any]]:
    """Start a mock fleet for ``cfg`` (its structure, UAV count, p, seed and faults) on free
    loopback ports and fly the mission on it. Returns the result and the mock's own counts.

    ``max_wall_rate_hz`` caps each telemetry stream in wall time: position at 10 Hz of sim
    time is 200 Hz of wall time at 20x; a lower cap saves CPU but delays arrival detection
    (in mission time) at high speed-ups. ``mock_profile`` is the mock's (e.g. ``strict``),
    ``profile`` the vehicles' (e.g. the grasp source). ``signing_key`` (32 bytes, 64 hex
    digits or a passphrase) signs both ends: the mock fleet and the mission's links."""
    cfg.validate()
    _check_signing(backend, signing_key)
    prep = prepare(cfg)
    async with mock_fleet_for(cfg, prep, speedup=speedup, autopilot=autopilot, packet_loss_pct=packet_loss_pct,
                              max_wall_rate_hz=max_wall_rate_hz, mock_profile=mock_profile,
                              signing_key=signing_key) as fleet:
        urls = fleet.connection_strings if backend == "mavlink" else fleet.mavsdk_connection_strings
        # the faults are the mock's; the mission itself flies without simulated ones
        result = await fly(replace(cfg, crashes=(), outages=()), urls, backend=backend, speedup=speedup, log=log,
                           on_start=mock_faults(cfg, fleet), profile=profile, origin=GeoOrigin(*fleet.configs[0].home), stop=stop,
                           signing_key=signing_key)
        counts = fleet.summary()
        mock: dict[str, Any] = {k: counts[k] for k in ("site_placed", "site_dropped", "separation_losses",
                                                       "min_separation_m")}
        if fleet.signing:
            mock["signing_rejected"] = sum(c for k, c in fleet.signing_stats().items() if k != "ok")
        result.extra.update({"backend": backend, "speedup": speedup, "autopilot": autopilot, **{f"mock_{k}": v for k, v in mock.items()}})
        return result, mock

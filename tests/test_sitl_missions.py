"""The ArduPilot SITL tier: skymason flies real ArduCopter firmware (``mission/sitl.py``).

Three SITL instances (system ids 1..3, homes where the deconfliction plan starts each UAV)
are shared by the module's missions: both strategies on both MAVLink backends, then a link
outage (UAV 2's SERIAL0 runs through a relay that drops everything for 10 s) and a vehicle
killed mid-mission (its process ended). Separation is measured from the firmware's own
GLOBAL_POSITION_INT, recorded on each instance's SERIAL2 (not the mission's link); landed
and disarmed from the firmware's own HEARTBEAT. With p = 0 and ``--grasp ack`` (ArduPilot's
gripper ACK says only that the servo moved: every placement is ack-only, unconfirmed).

Skipped, with the reason, when no SITL binary is found (``$SKYMASON_ARDUPILOT_SITL``,
``../shared/ardupilot/bin/arducopter``).
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass
from typing import Any

import pytest
import pytest_asyncio

from skymason.mission.config import MissionConfig
from skymason.mission.events import EventLog
from skymason.mission.mavlink_backend import fly, mock_layout
from skymason.mission.runner import prepare
from skymason.mission.sitl import SitlFleet, free_udp_ports, mission_homes, sitl_unavailable
from skymason.planner.separation import Separation
from skymason.vehicles.clock import Clock
from skymason.vehicles.flight_profile import FlightProfile
from skymason.vehicles.geo import DEFAULT_HOME
from skymason.worksite import SiteProcess, WorkSite

from tests.sitl_support import FirmwareWatch, UdpRelay

_WHY = sitl_unavailable()
pytestmark = [pytest.mark.sitl, pytest.mark.skipif(_WHY is not None, reason=f"ArduPilot SITL: {_WHY}")]

SPEEDUP = 5.0
ORIGIN = DEFAULT_HOME
WALL = "gen:segments=3,layers=1,length=0.6,seed=0"  # 4 bricks side by side: three UAVs at work at once
N = 3


def _cfg(**over: Any) -> MissionConfig:
    return MissionConfig(**{"structure": WALL, "uavs": N, "fail_prob": 0.0, "seed": 0, **over})


@dataclass
class Tier:
    fleet: SitlFleet
    watch: FirmwareWatch
    relay: UdpRelay
    urls: list[str]
    mavsdk_urls: list[str]
    site_port: int
    """Where every instance's SERIAL1 sends: a site process (skymason.worksite) watches there."""


@pytest_asyncio.fixture(scope="module", loop_scope="module", params=["centralized", "decentralized"])
async def tier(request: pytest.FixtureRequest) -> AsyncIterator[Tier]:
    """Three instances laid out for the strategy's plan (the airspace plan's spawn points and
    the lanes' differ: one fleet per strategy, one after the other), UAV 2 behind a relay,
    each watched on its SERIAL2 and seen by the site on its SERIAL1; streaming positions (the
    EKF is still converging: ~45 s simulated before the firmware arms, which the first
    mission's start-up waits out)."""
    homes = mission_homes(_cfg(strategy=request.param), ORIGIN)
    direct = free_udp_ports(4)
    watch_ports = free_udp_ports(N)
    [site_port] = free_udp_ports(1)
    relay = UdpRelay(vehicle_port=direct[3], mission_port=direct[1])
    async with relay, SitlFleet(homes, speedup=SPEEDUP, mission_ports=[direct[0], direct[3], direct[2]],
                                serial1=[site_port] * N, serial2=watch_ports) as fleet, \
            FirmwareWatch(watch_ports, ORIGIN) as watch:
        urls = [f"udpin:127.0.0.1:{p}" for p in direct[:3]]
        await watch.wait_streaming(60.0)
        yield Tier(fleet, watch, relay, urls, [u.replace("udpin:", "udpin://") for u in urls], site_port)


@contextlib.asynccontextmanager
async def _site(t: Tier, cfg: MissionConfig) -> AsyncIterator[tuple[SiteProcess, str]]:
    """A site process for ``cfg`` (its structure, pads, p and seed) watching the instances'
    SERIAL1; yields it and the URL the mission reads it on."""
    [listen] = free_udp_ports(1)
    work = WorkSite(mock_layout(cfg, prepare(cfg)).site, fail_prob=cfg.fail_prob, seed=cfg.seed)
    async with SiteProcess(work, ORIGIN, [f"udpin:127.0.0.1:{t.site_port}"], f"udpout:127.0.0.1:{listen}",
                           clock=Clock(SPEEDUP)) as site:
        yield site, f"udpin:127.0.0.1:{listen}"


async def _fly(t: Tier, cfg: MissionConfig, backend: str, log: EventLog | None = None, **kw: Any) -> Any:
    urls = t.urls if backend == "mavlink" else t.mavsdk_urls
    return await fly(cfg, urls[:cfg.uavs], backend=backend, speedup=SPEEDUP, origin=ORIGIN, log=log, **kw)


def _each_brick_once(r: Any, log: EventLog) -> None:
    assert r.complete, r.end_reason
    placed = [e["brick"] for e in log if e["event"] == "place_ok"]
    assert sorted(placed) == sorted(set(placed)) and len(placed) == r.bricks, placed


def _separation_kept(t: Tier, cfg: MissionConfig, since: float) -> None:
    detail: list[Any] = []
    losses, min_h = t.watch.separation(Separation(cfg.separation_m, cfg.separation_height_m), since, detail=detail)
    assert losses == 0, f"{losses} separation loss(es) in the firmware's positions, closest {min_h:.2f} m: {detail}"


async def _all_down(t: Tier, uavs: Any, timeout_s: float = 30.0) -> None:
    left = await t.watch.wait_landed_and_disarmed(list(uavs), timeout_s)
    assert left == [], f"UAV(s) {left} not landed and disarmed (the firmware's HEARTBEAT and relative altitude)"


P_OF = {("centralized", "mavlink"): 0.0, ("centralized", "mavsdk"): 0.25,
        ("decentralized", "mavlink"): 0.25, ("decentralized", "mavsdk"): 0.0}
"""Both strategies on both backends; p > 0 through the site once for each strategy."""


@pytest.mark.timeout(150)
@pytest.mark.asyncio(loop_scope="module")
@pytest.mark.parametrize("backend", ["mavlink", "mavsdk"])
@pytest.mark.parametrize("tier", ["centralized", "decentralized"], indirect=True)
async def test_both_strategies_complete_with_separation_kept(tier: Tier, backend: str,
                                                             request: pytest.FixtureRequest) -> None:
    """The whole wall, each brick once, nobody lost, every UAV landed and disarmed, no
    separation loss in the firmware's own positions. Centralized at p = 0 with ``--grasp ack``
    (ArduPilot's ACK says only that the servo moved: every placement ack-only); the
    communication-less strategy observes the wall, and p > 0 needs someone to decide grasps:
    those fly with the site process (skymason.worksite, watching each instance's SERIAL1) and
    its grasp sensor, and the site's wall must hold every brick (:data:`P_OF`)."""
    strategy = request.node.callspec.params["tier"]
    fail_prob = P_OF[strategy, backend]
    cfg = _cfg(strategy=strategy, fail_prob=fail_prob)
    log = EventLog()
    since = time.monotonic()
    if strategy == "centralized" and fail_prob == 0.0:
        r = await asyncio.wait_for(_fly(tier, cfg, backend, log), 130.0)
        assert r.confirmations == {"ack_only": r.bricks}
    else:
        async with _site(tier, cfg) as (site, url):
            r = await asyncio.wait_for(_fly(tier, cfg, backend, log, site=url, profile=FlightProfile(grasp="sensor")),
                                       130.0)
        seen = [(e.uav_id, round(e.time_s, 1), e.closed, tuple(round(x, 2) for x in e.at), e.result.outcome.name)
                for e in site.events]
        said = [(e["event"], e.get("uav"), e.get("brick"), round(e.get("t", 0), 1)) for e in log
                if e["event"] in ("place_ok", "place_fail", "pick_ok", "pick_fail", "takeover", "reallocated")]
        assert site.work.site.placed_brick_ids() == {b.id for b in prepare(cfg).structure.bricks}, \
            f"{site.summary()}\nsite saw {seen}\nmission said {said}"
        if fail_prob > 0:
            assert sum(u.pick_fails + u.place_fails for u in r.per_uav) > 0, "p > 0 and not one failed attempt"
    _each_brick_once(r, log)
    assert not any(u.lost for u in r.per_uav)
    await _all_down(tier, range(1, N + 1))
    _separation_kept(tier, cfg, since)


def _when_working(log: EventLog, uav: int) -> asyncio.Event:
    """Set once ``uav`` has picked a brick (it is at work, in the air, with a task)."""
    at_work = asyncio.Event()
    log.listeners.append(lambda rec: at_work.set() if rec["event"] == "pick_ok" and rec.get("uav") == uav else None)
    return at_work


@pytest.mark.timeout(150)
@pytest.mark.asyncio(loop_scope="module")
@pytest.mark.parametrize("tier", ["centralized"], indirect=True)
async def test_a_link_outage_of_10_s(tier: Tier) -> None:
    """UAV 2's link (a relay between its SERIAL0 and the mission) drops everything, both
    ways, for 10 wall seconds (50 simulated) once it is at work: the mission finds it lost
    (silence), re-allocates its task and completes the wall; when its link is back the UAV
    is brought down; every UAV ends landed and disarmed, no separation loss."""
    cfg = _cfg()
    log = EventLog()
    since = time.monotonic()
    at_work = _when_working(log, 2)

    async def outage() -> None:
        await at_work.wait()
        await tier.relay.outage(10.0)

    cut = asyncio.ensure_future(outage())
    try:
        r = await asyncio.wait_for(_fly(tier, cfg, "mavlink", log), 130.0)
    finally:
        await cut
    assert tier.relay.dropped > 0
    _each_brick_once(r, log)
    assert any(e["event"] == "lost" and e.get("uav") == 2 for e in log) or r.per_uav[1].lost, \
        [e for e in log if e.get("uav") == 2][-5:]
    await _all_down(tier, range(1, N + 1), 40.0)
    _separation_kept(tier, cfg, since)


@pytest.mark.timeout(150)
@pytest.mark.asyncio(loop_scope="module")
@pytest.mark.parametrize("tier", ["centralized"], indirect=True)
async def test_a_gps_failure_through_ardupilots_sim_parameters(tier: Tier) -> None:
    """UAV 1's simulated GPS is switched off (SIM_GPS1_ENABLE = 0: ArduPilot's own SITL
    parameter, libraries/SITL/SIM_GPS.cpp, ``have_lock = params.enabled && ...``) once it is at
    work. The firmware's EKF loses its position and its EKF failsafe lands it (FS_EKF_ACTION 1,
    Land) where it is and disarms it; the adapter sees it disarmed in flight (``grounded``), its
    robot retires and its airspace is given back, and UAVs 2 and 3 complete the wall; every
    UAV ends landed and disarmed, no separation loss among the UAVs in the air. The GPS is
    switched back on once UAV 1 is grounded (the EKF takes it again for the next mission)."""
    cfg = _cfg()
    log = EventLog()
    since = time.monotonic()
    at_work = _when_working(log, 1)

    grounded = asyncio.Event()
    log.listeners.append(lambda rec: grounded.set() if rec["event"] == "grounded" and rec.get("uav") == 1 else None)

    async def fail_gps() -> None:
        await at_work.wait()
        await tier.watch.set_param(1, "SIM_GPS1_ENABLE", 0.0)
        await grounded.wait()  # retired: the GPS back at once, so the EKF has it again by the next mission
        await tier.watch.set_param(1, "SIM_GPS1_ENABLE", 1.0)

    fail = asyncio.ensure_future(fail_gps())
    try:
        r = await asyncio.wait_for(_fly(tier, cfg, "mavlink", log), 130.0)
        await asyncio.wait_for(fail, 15.0)
        _each_brick_once(r, log)
        assert r.per_uav[0].lost and [e["uav"] for e in log if e["event"] == "grounded"] == [1]
        await _all_down(tier, range(1, N + 1), 60.0)
        _separation_kept(tier, cfg, since)
    finally:
        await tier.watch.set_param(1, "SIM_GPS1_ENABLE", 1.0)
    texts = [t for _, t in tier.watch.link(1).texts]
    assert any("EKF" in t or "GPS" in t for t in texts), texts[-10:]


@pytest.mark.timeout(150)
@pytest.mark.asyncio(loop_scope="module")
@pytest.mark.parametrize("tier", ["centralized"], indirect=True)
async def test_a_vehicle_killed_mid_mission(tier: Tier) -> None:
    """UAV 3's SITL process is killed (SIGKILL) once it is at work: the mission finds it lost,
    re-allocates its task, and UAVs 1 and 2 complete the wall, each brick once, and end landed
    and disarmed (the last test of the centralized fleet: UAV 3 stays dead)."""
    cfg = _cfg()
    log = EventLog()
    since = time.monotonic()
    at_work = _when_working(log, 3)

    async def kill() -> None:
        await at_work.wait()
        await tier.fleet.kill(3)

    killer = asyncio.ensure_future(kill())
    try:
        r = await asyncio.wait_for(_fly(tier, cfg, "mavlink", log), 130.0)
    finally:
        await killer
    _each_brick_once(r, log)
    assert r.per_uav[2].lost and not r.per_uav[0].lost and not r.per_uav[1].lost
    assert any(e["event"] == "reallocated" for e in log)
    await _all_down(tier, [1, 2], 30.0)
    _separation_kept(tier, cfg, since)

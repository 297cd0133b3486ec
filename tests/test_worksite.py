"""The work site as its own component (issue 21, item 1): one site model, two deployments.

- The model's contract (:mod:`skymason.worksite.model`), once, run against both deployments:
  the mock autopilot's built-in site (each DO_GRIPPER is an event; the ACK and the mock's site
  tell) and the site process watching a mock whose built-in site is off (the servo's
  SERVO_OUTPUT_RAW is the event; the site's grasp report and its site tell).
- Whole missions on the mock fleet with its built-in site off: the site process decides the
  grasps with p > 0, ``--grasp sensor`` and the site observation come from the site; the wall
  is complete as the site saw it, each brick placed once; centralized and communication-less.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import AsyncIterator
from dataclasses import dataclass
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as M

from skymason.mission.config import MissionConfig
from skymason.planner.separation import Separation
from skymason.mission.events import EventLog
from skymason.mission.mavlink_backend import fly, mock_layout
from skymason.mission.prepared import prepare
from skymason.mock_autopilot.fleet import MockFleet
from skymason.mock_autopilot.udp import free_udp_ports
from skymason.vehicles.clock import Clock
from skymason.vehicles.flight_profile import FlightProfile
from skymason.vehicles.geo import DEFAULT_HOME
from skymason.vehicles.mavlink_link import MavlinkLink
from skymason.vehicles.site_link import SiteLink
from skymason.vehicles.site_protocol import SITE_SYSTEM_ID, decode_site_grasp
from skymason.worksite.model import GripperOutcome as O, WorkSite
from skymason.worksite.process import GripperServo, SiteProcess
from skymason.worksite.site import Site, SiteSlot
from tests.helpers import G, mission_fleet, wall

SPEEDUP = 25.0
HOST = "127.0.0.1"
STOCK = (-5.0, 0.0, 0.0)
SLOTS = [SiteSlot(7, 0.0, 0.0, 0.0), SiteSlot(8, 0.0, 3.0, 0.0)]
FAR = (20.0, 20.0)


def _site() -> Site:
    return Site(SLOTS, stock=STOCK)


# -- the contract, as a script of gripper events ------------------------------------------------------
# (where the gripper is, the action: 1 grab / 0 release) -> outcome, holding after
SCRIPT_P0 = [
    ((FAR, 1), O.NOTHING_TO_GRAB, False),
    ((FAR, 0), O.NOTHING_HELD, False),
    (((STOCK[0], STOCK[1]), 1), O.GRABBED, True),
    ((FAR, 0), O.DROPPED, False),
    (((STOCK[0] + 0.7, STOCK[1]), 1), O.GRABBED, True),  # 0.7 m off the stock point: in the zone
    (((0.0, 0.0), 0), O.PLACED, False),
    (((STOCK[0], STOCK[1]), 1), O.GRABBED, True),
    (((0.1, 0.0), 0), O.DROPPED_ON_FILLED, False),
    (((STOCK[0], STOCK[1]), 1), O.GRABBED, True),
    (((0.0, 3.0), 0), O.PLACED, False),
]
EXPECT_P0 = {"placed": {7, 8}, "dropped": 2}


def test_the_model_alone_keeps_the_contract():
    """The sans-IO model itself, by commands and by observations (which only count changes)."""
    for feed in ("command", "observe"):
        ws = WorkSite(_site(), fail_prob=0.0, seed=3)
        for ((n, e), action), outcome, holding in SCRIPT_P0:
            if feed == "command":
                r = ws.grab(1, n, e, 0.0) if action == 1 else ws.release(1, n, e, 0.0, 1.0)
            else:
                r = ws.observe(1, closed=action == 1, north_m=n, east_m=e, down_m=0.0, time_s=1.0)
                if r is None:  # the first sighting open is no event
                    assert outcome is O.NOTHING_HELD
                    continue
            assert (r.outcome, ws.holding(1)) == (outcome, holding)
        assert ws.site.placed_brick_ids() == EXPECT_P0["placed"] and ws.site.dropped_bricks == EXPECT_P0["dropped"]
    ws = WorkSite(_site(), fail_prob=1.0, seed=3)
    assert ws.grab(1, *STOCK).outcome is O.GRAB_FAILED and not ws.holding(1)
    ws._of(1).holding = True
    assert ws.release(1, 0.0, 0.0, 0.0, 1.0).outcome is O.RELEASE_FAILED and ws.holding(1)
    assert ws.lose(1) and ws.site.dropped_bricks == 1


def test_a_gripper_servo_is_read_as_ardupilot_drives_it():
    s = GripperServo()
    assert [s.closed(p) for p in (1900, 1850, 1100, 1500, 1650, 0, 65535)] == [True, True, False, False, False, None, None]
    with pytest.raises(ValueError):
        GripperServo(grab_pwm=1100)


# -- the two deployments ------------------------------------------------------------------------
@dataclass
class _Deployment:
    fleet: MockFleet
    link: MavlinkLink
    site: Site  # where the bricks are decided
    sensor: SiteLink | None = None
    process: SiteProcess | None = None

    async def event(self, at: tuple[float, float], action: int) -> bool:
        """Teleport UAV 1 on the ground to ``at``, DO_GRIPPER ``action``; returns whether a
        brick is held after, as the deployment reports it."""
        v = self.fleet.vehicle(1)
        v.kin.north, v.kin.east = at
        v.kin.tn, v.kin.te = at
        await self.fleet.sleep_sim(1.0)  # the new position in the telemetry
        mark = self.sensor.grasp_sensor(1).mark() if self.sensor else 0
        ack = await self.link.command(1, M.MAV_CMD_DO_GRIPPER, (1, action), timeout_s=0.5 * SPEEDUP)
        assert ack is not None
        if self.sensor is None:  # the built-in site: its ACK tells
            return v.gripper.holding
        assert ack.result == M.MAV_RESULT_ACCEPTED  # a plain autopilot: the servo moved
        got = await self.sensor.grasp_sensor(1).wait(2.0 * SPEEDUP, after=mark, closed=action == 1)
        assert got is not None, "no grasp report from the site"
        return got[0]


@contextlib.asynccontextmanager
async def _deployment(kind: str, fail_prob: float) -> AsyncIterator[_Deployment]:
    clock = Clock(SPEEDUP)
    if kind == "builtin":
        async with MockFleet(1, site=_site(), speedup=SPEEDUP, fail_prob=fail_prob, seed=3, autopilot="ardupilot") as fleet:
            async with MavlinkLink(fleet.connection_strings[0], clock) as link:
                assert await link.wait_for(1, lambda s: s.heartbeat is not None, 10 * SPEEDUP)
                yield _Deployment(fleet, link, fleet.site)
        return
    gcs, serve = free_udp_ports(2)
    async with MockFleet(1, site=Site(SLOTS, stock=STOCK), speedup=SPEEDUP, autopilot="ardupilot", gcs_port=gcs,
                         builtin_site=False) as fleet:
        work = WorkSite(_site(), fail_prob=fail_prob, seed=3)
        # (the other way round from the missions below: the site listens, the mission's link connects)
        async with SiteProcess(work, fleet.site_origin, [f"udpin:{HOST}:{gcs}"], f"udpin:{HOST}:{serve}", clock=clock), \
                SiteLink(f"udpout:{HOST}:{serve}", clock, site_bricks=[s.brick_id for s in SLOTS]) as sensor, \
                MavlinkLink(fleet.connection_strings[0], clock) as link:
            assert await link.wait_for(1, lambda s: s.heartbeat is not None, 10 * SPEEDUP)
            assert await sensor.grasp_sensor(1).wait(10 * SPEEDUP) is not None, "the site never reported UAV 1"
            yield _Deployment(fleet, link, work.site, sensor)
            assert fleet.site.placed_brick_ids() == frozenset() and fleet.site.dropped_bricks == 0  # (the mock's own: unused)


@pytest.mark.asyncio
@pytest.mark.parametrize("kind", ["builtin", "site_process"])
async def test_the_contract_holds_in_both_deployments(kind):
    async with _deployment(kind, 0.0) as d:
        for (at, action), outcome, holding in SCRIPT_P0:
            assert await d.event(at, action) is holding, (kind, at, action, outcome)
        assert d.site.placed_brick_ids() == EXPECT_P0["placed"]
        assert d.site.dropped_bricks == EXPECT_P0["dropped"]
    async with _deployment(kind, 1.0) as d:  # p = 1: every grab fails
        assert await d.event(STOCK[:2], 1) is False
        assert await d.event(FAR, 0) is False
        assert d.site.placed_brick_ids() == frozenset() and d.site.dropped_bricks == 0


# -- hostile input -----------------------------------------------------------------------------
@pytest.mark.asyncio
async def test_a_bad_grasp_report_is_refused_in_one_line(caplog):
    clock = Clock(SPEEDUP)
    port, = free_udp_ports(1)
    async with SiteLink(f"udpin:{HOST}:{port}", clock, site_bricks=[7, 8]) as sensor, \
            MavlinkLink(f"udpout:{HOST}:{port}", clock, source_system=SITE_SYSTEM_ID) as peer:
        with caplog.at_level(logging.WARNING):
            peer.send(peer.mav.named_value_int_encode(0, b"GRASP1", 99))
            peer.send(peer.mav.named_value_int_encode(0, b"GRASP1", 3))
            got = await sensor.grasp_sensor(1).wait(2.0 * SPEEDUP)
        assert got is not None and got[:2] == (True, True)
        assert sensor.refused == 1
        assert sum("refused" in m for m in caplog.messages) == 1
    assert decode_site_grasp("GRASP1", 2) == (1, False, True)


# -- whole missions ----------------------------------------------------------------------------
SEVEN = wall([(0, 0.0, [G, G, G, G]), (1, 0.0, [G, G, G])])


async def _mission(strategy: str, backend: str = "mavlink", *, fail_prob: float = 0.25, seed: int = 2,
                   uavs: int = 2, deconflict: bool = True) -> tuple[Any, SiteProcess, MockFleet, EventLog]:
    # (centralized: --confirm-place, so that it too observes the wall through the site)
    cfg = MissionConfig(structure=SEVEN, uavs=uavs, strategy=strategy, fail_prob=fail_prob, seed=seed,
                        max_mission_s=900.0, confirm_place=strategy == "centralized", deconflict=deconflict)
    gcs, listen = free_udp_ports(2)
    clock = Clock(SPEEDUP)
    log = EventLog()
    layout = mock_layout(cfg, prepare(cfg))
    async with mission_fleet(cfg, speedup=SPEEDUP, autopilot="ardupilot", gcs_port=gcs, builtin_site=False,
                             max_wall_rate_hz=200.0) as fleet:
        work = WorkSite(layout.site, fail_prob=fail_prob, seed=seed)
        async with SiteProcess(work, fleet.site_origin, [f"udpin:{HOST}:{gcs}"], f"udpout:{HOST}:{listen}",
                               clock=clock, separation=Separation(cfg.separation_m, cfg.separation_height_m)) as site:
            urls = fleet.connection_strings if backend == "mavlink" else fleet.mavsdk_connection_strings
            r = await asyncio.wait_for(fly(cfg, urls, backend=backend, speedup=SPEEDUP, origin=fleet.site_origin, log=log,
                                           profile=FlightProfile(grasp="sensor"), site=f"udpin:{HOST}:{listen}"),
                                       timeout=100.0)
    return r, site, fleet, log


def _built_as_the_site_saw_it(r: Any, site: SiteProcess, fleet: MockFleet, log: EventLog) -> None:
    s = site.work.site
    ids = [p.brick_id for p in s.placements]
    assert r.complete, r.end_reason
    assert sorted(ids) == sorted(b.brick_id for b in s.slots), "the wall is complete as the site saw it"
    assert len(ids) == len(set(ids)), "each brick placed once"
    assert r.placed == len(s.slots)
    assert fleet.site.placed_brick_ids() == frozenset()  # the mock's own site: off
    outcomes = site.summary()["outcomes"]
    assert outcomes.get("PLACED") == len(s.slots)
    placed = log.of("place_ok")
    assert sorted(e["brick"] for e in placed) == sorted(ids), "the mission's placements are the site's"
    assert {e["confirmed_by"] for e in placed} <= {"sensor", "site"}
    assert site.summary()["requests"] > 0  # the robots' site observation came from the site


@pytest.mark.asyncio
@pytest.mark.parametrize("strategy,backend", [("centralized", "mavlink"), ("decentralized", "mavlink"),
                                              ("decentralized", "mavsdk")])
async def test_a_mission_on_a_site_process(strategy, backend):
    r, site, fleet, log = await _mission(strategy, backend)
    _built_as_the_site_saw_it(r, site, fleet, log)
    failed = site.summary()["outcomes"]
    assert failed.get("GRAB_FAILED", 0) + failed.get("RELEASE_FAILED", 0) > 0, "p > 0 failed nothing: seed?"
    # separation, measured by the site from the autopilots' own positions: none lost
    assert site.summary()["separation_losses"] == 0 == len(fleet.separation_losses)
    assert site.summary()["min_separation_m"] is not None


@pytest.mark.asyncio
async def test_the_site_sees_the_separation_losses_the_mock_sees():
    """Without deconfliction three UAVs on seven bricks fly through each other's volumes. The
    site, which knows only the telemetry (10 Hz samples), sees the losses of the same pairs as
    the mock's exact monitor, for as long (measured: 82.0 s against 82.2 s); it may split one
    loss in several where a pair hovers at the boundary, so the counts are not compared."""
    r, site, fleet, log = await _mission("centralized", uavs=3, deconflict=False, fail_prob=0.0)
    assert r.complete and site.monitor is not None
    mock, seen = fleet.separation_losses, site.monitor.all_losses
    assert mock, "no loss without deconfliction: the test shows nothing"
    assert {(x.a, x.b) for x in seen} == {(x.a, x.b) for x in mock}
    mock_s = sum(min(x.end_s, r.makespan_s) - x.start_s for x in mock)
    seen_s = sum(min(x.end_s, r.makespan_s) - x.start_s for x in seen)
    assert seen_s == pytest.approx(mock_s, rel=0.15), (seen_s, mock_s)
    assert site.summary()["separation_losses"] == len(seen) > 0


# -- the site as a process ----------------------------------------------------------------------
@pytest.mark.asyncio
async def test_skymason_site_runs_as_its_own_process():
    """``python -m skymason.worksite`` (= ``skymason site``) watching a mock whose built-in site
    is off: a grab at the stock is reported held by the site; SIGINT ends it with its summary."""
    import json
    import signal
    import sys

    cfg = MissionConfig(structure="icuas2020", uavs=1, deconflict=False)
    layout = mock_layout(cfg, prepare(cfg))
    gcs, listen = free_udp_ports(2)
    clock = Clock(SPEEDUP)
    async with MockFleet(1, site=layout.site, speedup=SPEEDUP, autopilot="ardupilot", gcs_port=gcs,
                         builtin_site=False) as fleet:
        o = fleet.site_origin
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "skymason.worksite", "--structure", "icuas2020", "--uavs", "1", "--no-deconflict",
            "--fail-prob", "0", "--speedup", str(SPEEDUP), "--origin", f"{o.lat_deg},{o.lon_deg},{o.alt_m}",
            "--watch", f"udpin:{HOST}:{gcs}", "--serve", f"udpout:{HOST}:{listen}", "--json",
            stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
        try:
            async with SiteLink(f"udpin:{HOST}:{listen}", clock, site_bricks=[s.brick_id for s in layout.site.slots]) as sensor, \
                    MavlinkLink(fleet.connection_strings[0], clock) as link:
                sensor_1 = sensor.grasp_sensor(1)
                assert await sensor_1.wait(30 * SPEEDUP) is not None, "the site process never reported UAV 1"
                st = layout.site.stock
                v = fleet.vehicle(1)
                v.kin.north, v.kin.east = v.kin.tn, v.kin.te = st[0], st[1]
                await fleet.sleep_sim(1.0)
                mark = sensor_1.mark()
                ack = await link.command(1, M.MAV_CMD_DO_GRIPPER, (1, 1), timeout_s=0.5 * SPEEDUP)
                assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
                got = await sensor_1.wait(3 * SPEEDUP, after=mark, closed=True)
                assert got is not None and got[0] is True
                observed = await sensor.site_source(1).observe()
                assert observed == frozenset()
        finally:
            if proc.returncode is None:
                proc.send_signal(signal.SIGINT)
            out, err = await asyncio.wait_for(proc.communicate(), 30.0)
    assert proc.returncode == 0, err.decode()
    summary = json.loads(out.decode().strip().splitlines()[-1])
    assert summary["outcomes"] == {"GRABBED": 1} and summary["vehicles"] == [1] and summary["placed"] == 0


@pytest.mark.asyncio
async def test_the_site_process_refuses_a_bad_peer_in_one_line(caplog):
    """A 'vehicle' on the watch link sending positions out of range, and a TUNNEL request for
    another system on the serve link: refused (one log line for the flood), no traceback; the
    site serves on. A vehicle with no position yet is reported open, nothing held."""
    clock = Clock(SPEEDUP)
    watch, listen = free_udp_ports(2)
    work = WorkSite(_site())
    async with SiteProcess(work, DEFAULT_HOME, [f"udpin:{HOST}:{watch}"], f"udpout:{HOST}:{listen}", clock=clock) as site, \
            SiteLink(f"udpin:{HOST}:{listen}", clock, site_bricks=[s.brick_id for s in SLOTS]) as sensor, \
            MavlinkLink(f"udpout:{HOST}:{watch}", clock, source_system=7, source_component=1) as bad:
        with caplog.at_level(logging.WARNING):
            bad.send(bad.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 3))
            for _ in range(20):
                bad.send(bad.mav.global_position_int_encode(0, 2_000_000_000, 0, 0, 0, 0, 0, 0, 0))
                bad.send(bad.mav.servo_output_raw_encode(0, 0, *([1900] * 8)))
            await asyncio.sleep(0.3)
            sensor.link.send(sensor.link.mav.tunnel_encode(99, 0, 32800, 0, bytes(128)), SITE_SYSTEM_ID)
            observed = await sensor.site_source(1).observe()  # the site still answers its own requests
        assert observed == frozenset()
        assert site.vehicles == (7,) and work.gripper_closed(7) is None  # no position: nothing decided
        # a vehicle without a position yet (before its GPS fix, lat = lon = 0), its gripper open: reported
        async with MavlinkLink(f"udpout:{HOST}:{watch}", clock, source_system=8, source_component=1) as early:
            early.send(early.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 3))
            await asyncio.sleep(0.1)
            early.send(early.mav.global_position_int_encode(0, 0, 0, 0, 0, 0, 0, 0, 0))
            early.send(early.mav.servo_output_raw_encode(0, 0, *([1500] * 8)))
            got = await sensor.grasp_sensor(8).wait(2.0 * SPEEDUP)
        assert got is not None and got[:2] == (False, False)
        assert sum("GLOBAL_POSITION_INT from system 7 refused" in m for m in caplog.messages) == 1
        assert site._watch_links[0].refused_messages == 20
        assert not any("Traceback" in m for m in caplog.messages)

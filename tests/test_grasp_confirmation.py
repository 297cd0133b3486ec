"""A wall is complete only when it is observed complete (issue 20, item 2).

- The adapters learn whether the autopilot's DO_GRIPPER ACK reports a grasp (the mock answers
  SKM_GRASP_ACK = 1; a foreign autopilot does not); ``--grasp ack`` on one that does not is
  warned about and its placements are counted unconfirmed, and the summary says so.
- Real gripper acknowledgements: PX4's (IN_PROGRESS, then ACCEPTED after PD_GRIPPER_TO; a
  resend in progress TEMPORARILY_REJECTED) and ArduPilot's (ACCEPTED at once), from the foreign
  autopilot's ``gripper_ack`` options, make no false failures with either backend.
- Take-off heights: ArduPilot's NAV_TAKEOFF is above home, PX4's is AMSL; a home that is not at
  the site origin's altitude still puts the vehicle at the site frame's flight altitude.
- ``--confirm-place`` with nothing observing the site ends (a named give-up), never loops.
"""

from __future__ import annotations

import asyncio
import logging
import math
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as M

from skymason.mission.cli import format_summary
from skymason.mission.config import MissionConfig
from skymason.mission.events import EventLog
from skymason.mission.mavlink_backend import demo, fly
from skymason.mission.metrics import MissionResult, UavStats
from skymason.vehicles.clock import Clock
from skymason.vehicles.flight_profile import FlightProfile
from skymason.vehicles.geo import GeoOrigin
from skymason.vehicles.mavlink import MavlinkVehicle
from skymason.vehicles.mavlink_link import MavlinkLink
from tests.autopilots.mavsdk_server import (
    GRIPPER_ACTION_GRAB,
    GRIPPER_ACTION_RELEASE,
    MAV_RESULT_IN_PROGRESS,
    MAV_RESULT_TEMPORARILY_REJECTED,
    ServerFleet,
    homes_in_a_row,
)
from tests.helpers import G, mission_fleet, wall

SPEEDUP = 20.0
SEVEN = wall([(0, 0.0, [G, G, G, G]), (1, 0.0, [G, G, G])])


async def _foreign(backend: str, *, grasp: str, gripper_ack: str = "immediate", confirm: bool = False,
                   seed: int = 1, max_mission_s: float = 300.0) -> tuple[MissionResult, EventLog, ServerFleet]:
    """The 7-brick wall on two foreign autopilots (MAVSDK's server plugins), p = 0.25."""
    log = EventLog()
    async with ServerFleet(2, speedup=SPEEDUP, fail_prob=0.25, seed=seed, gripper_ack=gripper_ack) as fleet:
        urls = fleet.pymavlink_urls if backend == "mavlink" else fleet.mavsdk_urls
        r = await asyncio.wait_for(fly(MissionConfig(structure=SEVEN, uavs=2, fail_prob=0.25, max_mission_s=max_mission_s,
                                                     confirm_place=confirm), urls,
                                       backend=backend, speedup=SPEEDUP, log=log,
                                       profile=FlightProfile(grasp=grasp)), timeout=100.0)
    return r, log, fleet


# -- who confirmed each placement -------------------------------------------------------------------
@pytest.mark.asyncio
async def test_grasp_ack_on_an_autopilot_whose_ack_reports_nothing_is_flagged_unconfirmed(caplog):
    """The issue's reproducer: --grasp ack on the foreign autopilot. Its ACK does not report a
    grasp (it does not answer SKM_GRASP_ACK): a loud warning at start-up, every placement counted
    'ACK only', the result flagged unconfirmed, and the summary never says plain 'complete'."""
    with caplog.at_level(logging.WARNING):
        r, log, fleet = await _foreign("mavlink", grasp="ack")
    assert any("does not report a grasp" in m and "UNCONFIRMED" in m for m in caplog.messages)
    placed = log.of("place_ok")
    assert placed and {e["confirmed_by"] for e in placed} == {"ack_only"}
    s = r.summary()
    assert s["confirmed"] is False and s["unconfirmed_placements"] == r.placed == len(placed)
    assert s["confirmations"] == {"ack_only": r.placed}
    assert {p["brick"] for p in s["placements"]} == {e["brick"] for e in placed}
    assert all(p["confirmed_by"] == "ack_only" for p in s["placements"])
    text = format_summary(r)
    assert "WARNING" in text and "ACK only (unconfirmed)" in text
    if r.complete:
        assert s["completion"] == f"complete (unconfirmed: {r.placed} placements by ACK only)"
        assert f"(complete (unconfirmed: {r.placed} placements by ACK only))" in text


@pytest.mark.asyncio
@pytest.mark.parametrize("backend", ["mavlink", "mavsdk"])
async def test_the_grasp_sensor_confirms_on_a_foreign_autopilot(backend):
    r, log, _ = await _foreign(backend, grasp="sensor")
    assert r.complete, r.end_reason
    assert {e["confirmed_by"] for e in log.of("place_ok")} == {"sensor"}
    s = r.summary()
    assert s["confirmed"] is True and s["completion"] == "complete" and s["confirmations"] == {"sensor": 7}
    assert "WARNING" not in format_summary(r) and "7 grasp sensor" in format_summary(r)


@pytest.mark.asyncio
@pytest.mark.parametrize("backend", ["mavlink", "mavsdk"])
async def test_the_mocks_ack_reports_the_grasp_and_its_strict_profiles_does_not(backend):
    """skymason's mock answers SKM_GRASP_ACK = 1: --grasp ack placements are confirmed by its
    grasp-reporting ACK. Its strict profile ACKs like a real autopilot (SKM_GRASP_ACK = 0)."""
    cfg = MissionConfig(uavs=2, seed=2, fail_prob=0.2, max_mission_s=90.0)
    r, _ = await demo(cfg, backend=backend, speedup=30.0)
    kinds = r.summary()["confirmations"]
    # (site: a slot found filled; found: a release the runtime found on the wall, e.g. cut short by the end)
    assert kinds.get("grasp_ack") and set(kinds) <= {"grasp_ack", "site", "found"}
    assert r.summary()["confirmed"]
    r, _ = await demo(cfg, backend=backend, speedup=30.0, mock_profile="strict",
                      profile=FlightProfile(gripper_offset_m=0.3))
    kinds = r.summary()["confirmations"]
    assert kinds.get("ack_only") and set(kinds) <= {"ack_only", "site"}
    assert r.summary()["confirmed"] is False and r.summary()["unconfirmed_placements"] == kinds["ack_only"]


def test_the_summary_counts_each_kind_and_qualifies_complete():
    u1, u2 = UavStats(1), UavStats(2)
    u1.placed_by.update({1: "sensor", 2: "site"})
    u2.placed_by.update({3: "ack_only"})
    r = MissionResult("w", "centralized", 2, 3, 3, True, 10.0, 5.0, 0, 0, per_uav=[u1, u2], expected_lower_bound_s=5.0)
    s = r.summary()
    assert s["confirmations"] == {"sensor": 1, "site": 1, "ack_only": 1}
    assert s["completion"] == "complete (unconfirmed: 1 placement by ACK only)" and not s["confirmed"]
    assert s["placements"] == [{"brick": 1, "uav": 1, "confirmed_by": "sensor"},
                               {"brick": 2, "uav": 1, "confirmed_by": "site"},
                               {"brick": 3, "uav": 2, "confirmed_by": "ack_only"}]
    text = format_summary(r)
    assert "1 grasp sensor, 1 site observation, 1 ACK only (unconfirmed)" in text
    assert "WARNING: 1 placement confirmed by nothing but a gripper ACK" in text and "UAV(s) 2" in text
    u2.placed_by[3] = "sensor"
    assert MissionResult("w", "centralized", 2, 4, 4, True, 10.0, 5.0, 0, 0, per_uav=[u1, u2]).summary()["confirmations"] \
        == {"sensor": 2, "site": 1, "found": 1}  # one placed before a resume


def test_a_simulated_mission_is_confirmed_by_the_simulation():
    from skymason.mission.runner import simulate

    r = simulate(MissionConfig(uavs=2, seed=3, fail_prob=0.2))
    assert r.complete and r.summary()["confirmations"] == {"simulated": r.placed}
    assert r.summary()["completion"] == "complete"


# -- real gripper acknowledgements -------------------------------------------------------------------
@pytest.mark.asyncio
async def test_px4s_gripper_ack_is_waited_for_not_resent():
    """PX4's payload deliverer answers a grab IN_PROGRESS, and ACCEPTED once PD_GRIPPER_TO (3 s)
    has run out; a copy sent meanwhile is TEMPORARILY_REJECTED. With an ACK timeout far below
    3 s, the link still sends the command once and returns the ACCEPTED."""
    async with ServerFleet(1, speedup=SPEEDUP, gripper_ack="px4") as fleet:
        clock = Clock(SPEEDUP)
        async with MavlinkLink(fleet.pymavlink_urls[0], clock) as link:
            assert await link.wait_for(1, lambda s: s.heartbeat is not None, 20.0)
            for action in (GRIPPER_ACTION_RELEASE, GRIPPER_ACTION_GRAB):  # (PX4 boots with it closed)
                t0 = clock.now()
                ack = await link.command(1, M.MAV_CMD_DO_GRIPPER, (1, action), timeout_s=0.5)
                assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
                assert clock.now() - t0 >= 2.9
            results = [r for _, _, r in fleet[1].gripper_acks]
            assert results == [MAV_RESULT_IN_PROGRESS, 0, MAV_RESULT_IN_PROGRESS, 0]
            # what the autopilot answers a resend in progress (the reference for the adapters)
            link.send(link.mav.command_long_encode(1, 1, M.MAV_CMD_DO_GRIPPER, 0, 1, GRIPPER_ACTION_RELEASE, 0, 0, 0, 0, 0), 1)
            link.send(link.mav.command_long_encode(1, 1, M.MAV_CMD_DO_GRIPPER, 1, 1, GRIPPER_ACTION_RELEASE, 0, 0, 0, 0, 0), 1)
            await clock.sleep(1.0)
            assert [r for _, _, r in fleet[1].gripper_acks][4:] == [MAV_RESULT_IN_PROGRESS, MAV_RESULT_TEMPORARILY_REJECTED]


@pytest.mark.asyncio
async def test_a_rejected_duplicate_is_not_the_answer_to_the_original():
    """The first copy's IN_PROGRESS is lost, the resend is TEMPORARILY_REJECTED (PX4: in
    progress): the link waits on, and the original's ACCEPTED is the result."""
    async with ServerFleet(1, speedup=SPEEDUP, gripper_ack="px4") as fleet:
        clock = Clock(SPEEDUP)
        async with MavlinkLink(fleet.pymavlink_urls[0], clock) as link:
            assert await link.wait_for(1, lambda s: s.heartbeat is not None, 20.0)
            state = link.system(1)
            real_acks = state.acks

            class LoseFirstInProgress(dict):  # the link's ACK table, losing the first IN_PROGRESS
                lost = False

                def __setitem__(self, k: int, v: Any) -> None:
                    if k == M.MAV_CMD_DO_GRIPPER and v.result == MAV_RESULT_IN_PROGRESS and not self.lost:
                        self.lost = True
                        return
                    super().__setitem__(k, v)

            state.acks = LoseFirstInProgress(real_acks)
            ack = await link.command(1, M.MAV_CMD_DO_GRIPPER, (1, GRIPPER_ACTION_RELEASE), timeout_s=0.5)
            assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
            assert [r for _, _, r in fleet[1].gripper_acks] == [MAV_RESULT_IN_PROGRESS, MAV_RESULT_TEMPORARILY_REJECTED, 0]


@pytest.mark.asyncio
@pytest.mark.parametrize("gripper_ack", ["px4", "ardupilot"])
@pytest.mark.parametrize("backend", ["mavlink", "mavsdk"])
async def test_real_gripper_acks_make_no_false_failures(backend, gripper_ack):
    """The whole wall with PX4's and ArduPilot's gripper ACKs (--grasp sensor): every failed
    grasp skymason counts is a grab that really closed on nothing, no copy of a gripper command
    is sent while one is in progress (no TEMPORARILY_REJECTED), and the makespan is the wall's
    work plus the gripper's own time, not the issue's 1.64x of false failures."""
    r, log, fleet = await _foreign(backend, grasp="sensor", gripper_ack=gripper_ack)
    assert r.complete, r.end_reason
    grabs = [e.detail for ap in fleet for e in ap.events_of("grab") if e.detail["near_stock"]]
    assert len(log.of("pick_fail")) == sum(1 for g in grabs if not g["got"])
    assert len(log.of("pick_ok")) == sum(1 for g in grabs if g["got"]) == 7 + len(log.of("dropped"))
    assert not [a for ap in fleet for a in ap.gripper_acks if a[2] == MAV_RESULT_TEMPORARILY_REJECTED]
    assert {e["confirmed_by"] for e in log.of("place_ok")} == {"sensor"}


@pytest.mark.asyncio
@pytest.mark.parametrize("backend", ["mavlink", "mavsdk"])
async def test_unconfirmed_grasps_on_px4_are_not_counted_failed(backend):
    """The issue's figure (24 of 47 grasps failed, --grasp ack/unconfirmed): an ACCEPTED after
    IN_PROGRESS is the answer, so a grasp counts failed only where the brick really was not got
    (nothing but the ACK tells, so the ones that closed on nothing pass for held: unconfirmed)."""
    r, log, fleet = await _foreign(backend, grasp="unconfirmed", gripper_ack="px4")
    assert not log.of("pick_fail")
    assert not [a for ap in fleet for a in ap.gripper_acks if a[2] == MAV_RESULT_TEMPORARILY_REJECTED]
    assert r.summary()["confirmed"] is False


# -- take-off heights ---------------------------------------------------------------------------------
async def _climb_height(url: str, origin: GeoOrigin, speedup: float, flight_alt_m: float = 3.0) -> float:
    clock = Clock(speedup)
    async with MavlinkLink(url, clock) as link:
        v = MavlinkVehicle(link, 1, origin=origin, flight_alt_m=flight_alt_m)
        await v.start()
        await clock.sleep(3.0)
        return -v.position.down_m


@pytest.mark.asyncio
async def test_ardupilot_takes_off_above_home_to_the_site_frames_flight_altitude():
    """The mock's ArduPilot reads NAV_TAKEOFF's param7 as metres above home (as ArduCopter).
    The site origin 2 m above the vehicle's home: skymason asks for 3 + 2 m, and the vehicle
    hovers 3 m above the site origin (it asked for 3 m, i.e. 1 m above the origin, before)."""
    cfg = MissionConfig(uavs=1, deconflict=False)
    async with mission_fleet(cfg, speedup=SPEEDUP, autopilot="ardupilot") as fleet:
        o = fleet.site_origin
        high = GeoOrigin(o.lat_deg, o.lon_deg, o.alt_m + 2.0)
        assert await _climb_height(fleet.connection_strings[0], high, SPEEDUP) == pytest.approx(3.0, abs=0.3)


@pytest.mark.asyncio
async def test_px4_takes_off_to_the_amsl_altitude_from_a_home_that_is_not_at_the_origins():
    """PX4's (and the foreign autopilot's) param7 is AMSL: with the site origin 1.5 m below the
    vehicle's home, it still hovers at the site frame's flight altitude (4 m above the origin)."""
    home = homes_in_a_row(1)[0]
    async with ServerFleet(1, speedup=SPEEDUP) as fleet:
        origin = GeoOrigin(home.lat_deg, home.lon_deg, home.alt_m - 1.5)
        h = await _climb_height(fleet.pymavlink_urls[0], origin, SPEEDUP, flight_alt_m=4.0)
    assert h == pytest.approx(4.0, abs=0.3)


# -- --confirm-place with nothing observing the site ----------------------------------------------------
@pytest.mark.asyncio
async def test_confirm_place_with_nothing_observing_the_site_ends_with_a_named_reason():
    """Nothing observing the site is refused on the ground (start-up's check). A camera that
    answers then and goes dark in the air: a placement cannot be confirmed, each UAV gives up
    after its first release with a named reason, none loops on a brick (the issue: 213
    times), and the mission ends long before its time limit."""
    from skymason.vehicles.site_source import CallbackSiteSource

    class DarkAfterTakeOff:
        def __init__(self) -> None:
            self.calls = 0

        def __call__(self) -> set[int]:
            self.calls += 1
            if self.calls > 1:  # the ground check's look, then nothing
                raise OSError("camera offline")
            return set()

    log = EventLog()
    async with ServerFleet(2, speedup=SPEEDUP, seed=1) as fleet:
        # (undeconflicted: a UAV that gives up over a slot keeps its air there, and the other waits
        # for it until the stall timeout, which is the deconfliction's to fix, not this test's)
        r = await asyncio.wait_for(fly(MissionConfig(structure=SEVEN, uavs=2, max_mission_s=600.0, confirm_place=True,
                                                     deconflict=False),
                                       fleet.pymavlink_urls, speedup=SPEEDUP, log=log, profile=FlightProfile(grasp="sensor"),
                                       site_source=lambda v: CallbackSiteSource(DarkAfterTakeOff(), uav_id=v.uav_id,
                                                                                name="test camera")),
                                   timeout=100.0)
    gave_up = log.of("gave_up")
    assert sorted(e["uav"] for e in gave_up) == [1, 2]
    assert all("nothing observes the site" in e["reason"] and "camera offline" in e["reason"] for e in gave_up)
    assert len(log.of("releasing")) == 2
    assert not log.of("place_ok") and not r.complete
    assert max(e["t"] for e in log) < 300.0


@pytest.mark.asyncio
async def test_releases_the_site_never_shows_end_in_a_give_up():
    """A site observation that works but never shows the brick (here: an empty wall, always)
    makes a UAV give up after MAX_UNCONFIRMED_PLACES releases of one brick, not loop."""
    from skymason.mission.pick_and_place import MAX_UNCONFIRMED_PLACES
    from skymason.vehicles.site_source import CallbackSiteSource

    log = EventLog()
    async with ServerFleet(1, speedup=SPEEDUP, seed=3) as fleet:
        r = await asyncio.wait_for(fly(MissionConfig(structure=SEVEN, uavs=1, max_mission_s=900.0, confirm_place=True),
                                       fleet.pymavlink_urls, speedup=SPEEDUP, log=log, profile=FlightProfile(grasp="sensor"),
                                       site_source=lambda v: CallbackSiteSource(set, uav_id=v.uav_id, name="blind camera")),
                                   timeout=100.0)
    assert [e["reason"] for e in log.of("gave_up")] == [f"{MAX_UNCONFIRMED_PLACES} releases in a row not confirmed by "
                                                         "the site observation"]
    assert not r.complete and len(log.of("releasing")) == MAX_UNCONFIRMED_PLACES
    assert math.isfinite(max(e["t"] for e in log))

"""Start-up never leaves a vehicle in the air (issue 20, item 1), on an autopilot we did not write.

The foreign autopilot (tests/autopilots/mavsdk_server.py, MAVSDK's server plugins) is the
judge: its own event record says whether it was ever asked to arm, and its snapshot where it
is. Everything that can be checked on the ground (the site observation, the grasp sensor, a
vehicle that answers) is checked before the first arm command; whatever ends a start-up
after a vehicle took off (a vehicle that cannot take off, SIGINT/SIGTERM) sends it home.
"""

from __future__ import annotations

import asyncio
import json
import time

import pytest

from tests.autopilots.mavsdk_server import ServerFleet

SPEEDUP = 20.0


def _wall():
    from tests.helpers import G, wall

    return wall([(0, 0.0, [G, G, G, G]), (1, 0.0, [G, G, G])])


def _arm_requests(fleet: ServerFleet) -> list[int]:
    """The system ids that were ever asked to arm."""
    return sorted({ap.system_id for ap in fleet for e in ap.events_of("arm") if e.detail.get("arm")})


def _cfg(**kw):
    from skymason.mission.config import MissionConfig

    return MissionConfig(structure=_wall(), uavs=2, max_mission_s=150.0, **kw)


async def _wait(pred, timeout_s: float, what: str) -> None:
    end = time.monotonic() + timeout_s
    while not pred():
        assert time.monotonic() < end, f"timed out after {timeout_s} s waiting for {what}"
        await asyncio.sleep(0.05)


@pytest.mark.asyncio
@pytest.mark.parametrize("backend", ["mavlink", "mavsdk"])
async def test_a_communication_less_mission_without_site_observation_arms_nothing(backend):
    """The foreign autopilot does not speak the TUNNEL site protocol: refused on the ground
    (it was refused only after arming and a 5 m take-off)."""
    from skymason.mission.events import EventLog
    from skymason.mission.mavlink_backend import MissionSetupError, fly

    log = EventLog()
    async with ServerFleet(2, speedup=SPEEDUP, seed=1) as fleet:
        urls = fleet.pymavlink_urls if backend == "mavlink" else fleet.mavsdk_urls
        with pytest.raises(MissionSetupError, match="nothing was armed") as err:
            await asyncio.wait_for(fly(_cfg(strategy="decentralized"), urls, backend=backend, speedup=SPEEDUP,
                                       log=log), timeout=60.0)
        assert _arm_requests(fleet) == []
        assert all(ap.snapshot().landed for ap in fleet)
    assert err.value.result is not None and err.value.result.end_reason.startswith("set-up failed")
    events = [e["event"] for e in log.records]
    assert events[0] == "setup_failed" and events[-1] == "mission_end"


@pytest.mark.asyncio
async def test_grasp_sensor_that_never_reports_is_refused_on_the_ground():
    """`--grasp sensor` with no sensor left the vehicle 0.2 m above the stock with its gripper
    closed, never sent home. Now the sensor is asked for on the ground, before arming."""
    from skymason.mission.mavlink_backend import MissionSetupError, fly
    from skymason.vehicles.flight_profile import FlightProfile

    async with ServerFleet(2, speedup=SPEEDUP, seed=1) as fleet:
        fleet[2]._send_grasp = lambda: None  # UAV 2's sensor is not running
        with pytest.raises(MissionSetupError, match=r"UAV\(s\) 2 gave no grasp sensor report on the ground"):
            await asyncio.wait_for(fly(_cfg(), fleet.pymavlink_urls, speedup=SPEEDUP,
                                       profile=FlightProfile(grasp="sensor")), timeout=60.0)
        assert _arm_requests(fleet) == []


@pytest.mark.asyncio
async def test_a_vehicle_that_cannot_take_off_sends_the_airborne_ones_home():
    """UAV 2 never passes its pre-arm checks; UAV 1 is already up when start-up gives up on
    UAV 2: UAV 1 is sent home (RETURN_TO_LAUNCH) and lands, and the log says so."""
    from skymason.mission.events import EventLog
    from skymason.mission.mavlink_backend import MissionSetupError, fly
    from skymason.vehicles.flight_profile import FlightProfile

    log = EventLog()
    async with ServerFleet(2, speedup=SPEEDUP, seed=1) as fleet:
        fleet[2].prearm_s = 1e9  # never armable
        with pytest.raises(MissionSetupError, match="UAV 2") as err:
            await asyncio.wait_for(fly(_cfg(), fleet.pymavlink_urls, speedup=SPEEDUP, log=log,
                                       profile=FlightProfile(grasp="sensor", ready_timeout_s=30.0)), timeout=60.0)
        assert 1 in _arm_requests(fleet)
        await _wait(lambda: fleet[1].snapshot().landed, 30.0, "UAV 1 to land")
        assert any(e.detail.get("phase") in ("rtl", "rtl_land") for e in fleet[1].events_of("phase"))
    assert err.value.result.extra["brought_down"] == [1, 2]  # 2 was sent an arm command too
    assert [e["uav"] for e in log.records if e["event"] == "go_home"] == [1, 2]


@pytest.mark.asyncio
async def test_a_stop_during_start_up_sends_the_airborne_ones_home():
    """SIGINT during start-up printed 'sending the vehicles home' and sent nothing. The stop
    event (what the CLI's SIGINT/SIGTERM handler sets) ends start-up: UAV 1, airborne, is
    sent home; UAV 2, never armed, is left alone; the result and the log say stopped."""
    from skymason.mission.events import EventLog
    from skymason.mission.mavlink_backend import fly
    from skymason.vehicles.flight_profile import FlightProfile

    log = EventLog()
    stop = asyncio.Event()
    async with ServerFleet(2, speedup=SPEEDUP, seed=1) as fleet:
        fleet[2].prearm_s = 1e9
        mission = asyncio.ensure_future(fly(_cfg(), fleet.pymavlink_urls, speedup=SPEEDUP, log=log, stop=stop,
                                            profile=FlightProfile(grasp="sensor", ready_timeout_s=600.0)))
        await _wait(lambda: -fleet[1].snapshot().down_m > 1.0 or mission.done(), 40.0, "UAV 1 to take off")
        stop.set()
        r = await asyncio.wait_for(mission, timeout=30.0)
        await _wait(lambda: fleet[1].snapshot().landed, 30.0, "UAV 1 to land")
    assert r.end_reason == "stopped (SIGINT/SIGTERM) during start-up" and not r.complete
    events = [(e["event"], e["uav"]) for e in log.records]
    assert events[0] == ("stopped", None) and events[-1] == ("mission_end", None)
    assert ("go_home", 1) in events


def test_the_cli_prints_the_summary_and_one_line_when_start_up_fails(tmp_path, capsys):
    """A refused start-up still writes its event log and summary, then the one-line reason."""
    from skymason.mission.cli import main

    events = tmp_path / "events.jsonl"
    with ServerFleet(2, speedup=SPEEDUP, seed=1) as fleet:
        code = main(["run", "--backend", "mavlink", *sum((["--connect", u] for u in fleet.pymavlink_urls), []),
                     "--uavs", "2", "--strategy", "decentralized", "--speedup", str(SPEEDUP),
                     "--events", str(events), "--json"])
        assert _arm_requests(fleet) == []
    out, err = capsys.readouterr()
    assert code == 2
    summary = json.loads(out)
    assert summary["complete"] is False and summary["end_reason"].startswith("set-up failed")
    assert err.strip().count("\n") == 0 and "nothing was armed" in err
    recs = [json.loads(x) for x in events.read_text().splitlines()]
    assert recs[0]["event"] == "setup_failed" and recs[-1]["event"] == "mission_end"


@pytest.mark.asyncio
async def test_confirm_place_with_nothing_observing_the_site_is_refused_on_the_ground():
    """`--confirm-place` with nothing observing the site looped on one brick 213 times: now
    it is refused before anything is armed."""
    from skymason.mission.mavlink_backend import MissionSetupError, fly

    async with ServerFleet(2, speedup=SPEEDUP, seed=1) as fleet:
        with pytest.raises(MissionSetupError, match="--confirm-place needs to observe the construction"):
            await asyncio.wait_for(fly(_cfg(confirm_place=True), fleet.pymavlink_urls, speedup=SPEEDUP), timeout=60.0)
        assert _arm_requests(fleet) == []

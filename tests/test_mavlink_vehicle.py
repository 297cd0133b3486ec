"""The pymavlink vehicle adapter against the mock autopilot, over UDP loopback."""

import asyncio
import os

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from skymason.mock_autopilot.fleet import MockFleet
from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.library import load_structure
from skymason.mission.config import MissionConfig
from skymason.mission.events import EventLog
from skymason.mission.mavlink_backend import MissionSetupError, demo, fly
from skymason.mission.runner import run_mission
from skymason.vehicles.base import VehicleError, VehicleLost
from skymason.vehicles.clock import Clock
from skymason.vehicles.geo import GeoOrigin
from skymason.vehicles.mavlink import MavlinkVehicle
from skymason.vehicles.mavlink_link import LinkError, MavlinkLink, parse_connection_string
from tests.helpers import mission_fleet

SPEEDUP = 30.0


def fleet_for(cfg, **kw):
    """The mock fleet ``cfg``'s mission flies on: laid out by its deconfliction plan (the
    default path: the plan's pads and spawns), or the old line behind the stock when ``cfg``
    says ``deconflict=False``."""
    return mission_fleet(cfg, speedup=kw.pop("speedup", SPEEDUP), **kw)


# One vehicle driven by hand, no mission: what is tested (a lost link, the gripper, start-up,
# the cruise speed) has nothing to do with separation, and it picks at the stock point itself,
# so the old undeconflicted layout (no pick pads), asked for explicitly.
BY_HAND = MissionConfig(uavs=1, deconflict=False)


def assert_built_once_in_order(structure, log, site):
    order = [e["brick"] for e in log if e["event"] == "place_ok"]
    assert sorted(order) == sorted(b.id for b in structure.bricks)
    assert AssemblyGraph(structure).is_order_valid(order)
    assert site.placed_brick_ids() == {b.id for b in structure.bricks}


@pytest.mark.asyncio
async def test_full_mission_three_mock_vehicles_over_udp():
    s = load_structure("icuas2020")
    log = EventLog()
    cfg = MissionConfig(uavs=3)
    async with fleet_for(cfg, fail_prob=0.25, seed=3) as fleet:
        r = await fly(cfg, fleet.connection_strings, origin=fleet.site_origin, speedup=SPEEDUP, log=log)
        assert r.complete, r.end_reason
        assert_built_once_in_order(s, log, fleet.site)
        assert r.per_uav[0].pick_fails + r.per_uav[1].pick_fails + r.per_uav[2].pick_fails > 0  # p = 0.25 on the mock


@pytest.mark.asyncio
# Known intermittent failure (seen once in a few runs of the MAVLink files together, never
# alone): the 60 s shared-bus mission under load. A failure must repeat three times to count.
@pytest.mark.flaky(reruns=2)
async def test_one_shared_link_serves_every_vehicle_ardupilot_flavour():
    log = EventLog()
    cfg = MissionConfig(uavs=2, max_mission_s=60.0)
    async with fleet_for(cfg, fail_prob=0.1, seed=1, shared_port=True, autopilot="ardupilot") as fleet:
        [url] = set(fleet.connection_strings)
        await fly(cfg, [url], speedup=SPEEDUP, log=log, origin=fleet.site_origin)
        placed = [e for e in log if e["event"] == "place_ok"]
        assert {e["uav"] for e in placed} == {1, 2}
        assert len(placed) >= 4
        # the time limit may cut a release whose ACK was still on its way: at most one per UAV
        assert {e["brick"] for e in placed} <= fleet.site.placed_brick_ids()
        assert len(fleet.site.placed_brick_ids()) <= len(placed) + 2


@pytest.mark.asyncio
async def test_crashed_vehicle_is_reported_lost_and_its_task_reallocated():
    s = load_structure("icuas2020")
    log = EventLog()
    cfg = MissionConfig(uavs=3)
    async with fleet_for(cfg, fail_prob=0.0, seed=2) as fleet:
        clock = Clock(SPEEDUP)
        links = [await MavlinkLink(u, clock).open() for u in fleet.connection_strings]
        vs = [MavlinkVehicle(l, k, site_bricks=[b.id for b in s.bricks], origin=fleet.site_origin) for k, l in enumerate(links, 1)]
        crash_at = {}

        async def crash_later():
            # crash UAV 2 on the way to a brick it was given after 20 s (it then holds a task)
            await clock.sleep(20.0)
            while not any(e["event"] == "assigned" and e["uav"] == 2 and e["t"] >= 20.0 for e in log):
                await clock.sleep(0.2)
            await clock.sleep(2.0)
            crash_at["t"] = clock.now()
            fleet.crash(2)

        killer = asyncio.ensure_future(crash_later())
        r = await run_mission(cfg, vehicles=vs, clock=clock, log=log)
        await killer
        for l in links:
            await l.close()
    assert r.complete and r.per_uav[1].lost
    [lost] = log.of("lost")
    assert lost["uav"] == 2
    assert 0 <= lost["t"] - crash_at["t"] <= vs[1].link_timeout_s + 2.0  # noticed within a few (scaled) seconds
    assert r.reallocations >= 1 and log.of("reallocated")[0]["reason"] == "lost"
    assert_built_once_in_order(s, log, fleet.site)


@pytest.mark.asyncio
async def test_action_raises_vehicle_lost():
    s = load_structure("icuas2020")
    async with fleet_for(BY_HAND) as fleet:
        clock = Clock(SPEEDUP)
        async with MavlinkLink(fleet.connection_strings[0], clock) as link:
            v = MavlinkVehicle(link, 1, site_bricks=[b.id for b in s.bricks], origin=fleet.site_origin)
            await v.start()
            fleet.crash(1)
            with pytest.raises(VehicleLost, match="UAV 1"):
                await v.fly_to(s.stock.above(3.0))
            assert not (await v.health()).alive


@pytest.mark.asyncio
async def test_observe_site_and_gripper_through_the_adapter():
    s = load_structure("icuas2020")
    async with fleet_for(BY_HAND, fail_prob=0.0) as fleet:
        clock = Clock(SPEEDUP)
        async with MavlinkLink(fleet.connection_strings[0], clock) as link:
            v = MavlinkVehicle(link, 1, site_bricks=[b.id for b in s.bricks], origin=fleet.site_origin)
            await v.start()
            assert await v.observe_site() == frozenset()
            hover = s.stock.above(2.0)
            await v.fly_to(hover, precise=True)  # (points of transit are reached within 0.5 m / 0.3 m)
            assert v.position.distance_to(hover) < 0.25
            assert await v.pick(s.brick(2), s.stock)
            assert (await v.health()).holding_brick
            await v.fly_to(s.safe_point(s.brick(2)))
            assert await v.place(s.brick(2))
            assert await v.observe_site() == {2}
            assert fleet.site.placed_brick_ids() == {2}


@pytest.mark.asyncio
async def test_no_vehicle_is_a_clear_setup_error():
    with pytest.raises(MissionSetupError, match="no heartbeat"):
        await fly(MissionConfig(uavs=1), ["udpin:127.0.0.1:0"], speedup=100.0)


@pytest.mark.asyncio
async def test_demo_one_liner_and_mock_counts():
    r, mock = await demo(MissionConfig(uavs=3, seed=4), speedup=SPEEDUP)
    assert r.complete and mock["site_placed"] == r.bricks == 23 and r.extra["backend"] == "mavlink"
    # the bound is measured from what the vehicles took, so a MAVLink run never beats it either
    assert 0.0 < r.lower_bound_s <= r.makespan_s and r.efficiency <= 1.0


def test_connection_strings():
    assert parse_connection_string("udp:0.0.0.0:14550").kind == "udpin"
    assert parse_connection_string("udpout:127.0.0.1:14550").port == 14550
    assert parse_connection_string("tcp:127.0.0.1:5760").kind == "tcp"
    assert parse_connection_string("serial:/dev/ttyUSB0:921600").baud == 921600
    with pytest.raises(LinkError, match="bad connection string"):
        parse_connection_string("http://x")


def _heartbeat_bytes(sysid=1):
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    return mav.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, 0).pack(mav)


@pytest.mark.asyncio
async def test_serial_link_over_a_pty():
    master, slave = os.openpty()
    try:
        clock = Clock()
        async with MavlinkLink(f"serial:{os.ttyname(slave)}:57600", clock) as link:
            # garbage and a truncated packet first: the link resynchronises on later packets
            os.write(master, b"\x00garbage" + _heartbeat_bytes(7)[:7])
            os.write(master, _heartbeat_bytes(7) * 3)
            assert await link.wait_for(7, lambda s: s.heartbeat is not None, 2.0)
            link.send(link.mav.command_long_encode(7, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0), 7)
            await asyncio.sleep(0.05)
            data = os.read(master, 1024)
            m = mavlink2.MAVLink(None).parse_buffer(data)
            [cmd] = [x for x in m if x.get_type() == "COMMAND_LONG"]
            assert cmd.target_system == 7
            # the link is a ground station: it sends its own HEARTBEAT (MAV_TYPE_GCS)
            assert any(x.get_type() == "HEARTBEAT" and x.type == mavlink2.MAV_TYPE_GCS for x in m)
    finally:
        os.close(master)
        os.close(slave)


@pytest.mark.asyncio
async def test_tcp_link_and_command_resend():
    """A TCP peer that ignores the first COMMAND_LONG: the link resends with confirmation 1."""
    seen = []

    async def peer(reader, writer):
        mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        writer.write(_heartbeat_bytes(1))
        parser = mavlink2.MAVLink(None)
        while data := await reader.read(1024):
            for m in parser.parse_buffer(data) or []:
                if m.get_type() == "COMMAND_LONG":
                    seen.append(m.confirmation)
                    if m.confirmation >= 1:
                        writer.write(mav.command_ack_encode(m.command, 0, 0, 0, 255, 190).pack(mav))
        writer.close()

    server = await asyncio.start_server(peer, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    try:
        async with MavlinkLink(f"tcp:127.0.0.1:{port}", Clock()) as link:
            assert await link.wait_for(1, lambda s: s.heartbeat is not None, 2.0)
            ack = await link.command(1, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (1,), timeout_s=0.2, retries=3)
            assert ack is not None and ack.result == 0
            assert seen[:2] == [0, 1]
    finally:
        server.close()
        await server.wait_closed()


@pytest.mark.asyncio
async def test_signing_signs_outgoing_packets():
    key = bytes(range(32))
    master, slave = os.openpty()
    try:
        async with MavlinkLink(f"serial:{os.ttyname(slave)}", Clock(), signing_key=key) as link:
            link.send(link.mav.heartbeat_encode(6, 8, 0, 0, 0))
            await asyncio.sleep(0.05)
            data = os.read(master, 1024)
        assert data[2] & 0x01  # MAVLINK_IFLAG_SIGNED
        good = mavlink2.MAVLink(None)
        good.signing.secret_key = key
        assert good.parse_buffer(data)[0].get_type() == "HEARTBEAT"
        bad = mavlink2.MAVLink(None)
        bad.signing.secret_key = bytes(32)
        bad.robust_parsing = True
        out = bad.parse_buffer(data) or []
        assert not [m for m in out if m.get_type() == "HEARTBEAT"]
    finally:
        os.close(master)
        os.close(slave)


@pytest.mark.asyncio
async def test_signed_mission_runs_on_the_mock():
    log = EventLog()
    key = os.urandom(32)
    cfg = MissionConfig(uavs=1, max_mission_s=40.0)
    async with fleet_for(cfg, signing_key=key) as fleet:  # a signing link hears only a signing vehicle
        await fly(cfg, fleet.connection_strings, origin=fleet.site_origin, speedup=SPEEDUP, log=log,
                  signing_key=key)
        assert fleet.signing_stats(1)["ok"] > 0 and fleet.signing_stats(1)["unsigned"] == 0
    assert log.of("place_ok")


@pytest.mark.asyncio
async def test_communication_less_strategy_over_mavlink_observes_the_mock_site():
    log = EventLog()
    r, mock = await demo(MissionConfig(uavs=3, seed=2, strategy="decentralized"), speedup=SPEEDUP, log=log)
    assert r.complete and mock["site_placed"] == r.bricks == 23
    assert 0.0 < r.lower_bound_s <= r.makespan_s
    order = [e["brick"] for e in log if e["event"] == "place_ok"]
    s = load_structure("icuas2020")
    assert sorted(order) == sorted(b.id for b in s.bricks) and AssemblyGraph(s).is_order_valid(order)


@pytest.mark.asyncio
async def test_demo_with_a_mock_crash_completes():
    """The mock crashes UAV 2 mid-mission; a brick it released just before going silent is
    found on the wall by the UAV sent to place it again (found_placed), not re-fetched forever."""
    from skymason.mission.config import CrashSpec

    log = EventLog()
    r, mock = await demo(MissionConfig(uavs=3, seed=0, crashes=(CrashSpec(2, 40.0),)), speedup=SPEEDUP, log=log)
    assert r.complete and mock["site_placed"] == r.bricks == 23
    assert [e["uav"] for e in log.of("lost")] == [2]


@pytest.mark.asyncio
async def test_outgoing_packets_carry_increasing_sequence_numbers():
    master, slave = os.openpty()
    try:
        async with MavlinkLink(f"serial:{os.ttyname(slave)}", Clock()) as link:
            for _ in range(3):
                link.send(link.mav.heartbeat_encode(6, 8, 0, 0, 0))
            await asyncio.sleep(0.05)
            data = os.read(master, 1024)
        msgs = mavlink2.MAVLink(None).parse_buffer(data)
        seqs = [m.get_seq() for m in msgs]  # the link's own GCS heartbeat comes first
        assert len(seqs) == 4 and seqs == list(range(seqs[0], seqs[0] + 4))
    finally:
        os.close(master)
        os.close(slave)


@pytest.mark.asyncio
@pytest.mark.parametrize("strategy", ["centralized", "decentralized"])
async def test_outage_longer_than_the_link_timeout_then_the_uav_rejoins(strategy):
    from skymason.mission.config import OutageSpec

    log = EventLog()
    r, mock = await demo(MissionConfig(uavs=3, seed=1, strategy=strategy, outages=(OutageSpec(1, 30.0, 60.0),)),
                         speedup=SPEEDUP, log=log)
    assert r.complete and mock["site_placed"] == r.bricks == 23
    [lost] = [e for e in log.of("lost") if e["uav"] == 1]
    [back] = [e for e in log.of("rejoined") if e["uav"] == 1]
    assert back["t"] > lost["t"] and not r.per_uav[0].lost
    assert any(e["uav"] == 1 and e["t"] > back["t"] for e in log.of("place_ok"))


@pytest.mark.asyncio
async def test_lossy_link_is_not_a_lost_vehicle():
    """20% packet loss each way: ACKs get lost and are resent; nobody is reported lost."""
    log = EventLog()
    r, mock = await demo(MissionConfig(uavs=3, seed=5), speedup=SPEEDUP, log=log, packet_loss_pct=20.0)
    assert r.complete and mock["site_placed"] == r.bricks == 23
    assert not log.of("lost")


@pytest.mark.asyncio
@pytest.mark.parametrize("strategy", ["centralized", "decentralized"])
async def test_a_second_mission_on_a_built_wall_starts_from_what_it_sees(strategy):
    s = load_structure("icuas2020")
    # both missions fly by the one plan the fleet is laid out by (the strategy's: its pads and spawns)
    cfg = MissionConfig(uavs=3, strategy=strategy)
    async with fleet_for(cfg, fail_prob=0.0, seed=1) as fleet:
        r1 = await fly(cfg, fleet.connection_strings, origin=fleet.site_origin, speedup=SPEEDUP)
        assert r1.complete
        log = EventLog()
        r2 = await fly(cfg, fleet.connection_strings, origin=fleet.site_origin, speedup=SPEEDUP, log=log)
    assert r2.complete and r2.dropped_bricks == 0 and not log.of("place_ok")
    assert log.of("mission_start")[0]["already_placed"] == sorted(b.id for b in s.bricks)


# -- autopilots that are stricter than our default mock (issue 8) ----------------------------------
@pytest.mark.asyncio
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_strict_start_up_waits_retries_and_takes_off_to_the_autopilots_height(autopilot):
    """The strict profile: not armable for 3 s after boot (pre-arm checks unhealthy, arming
    TEMPORARILY_REJECTED), mode switches DENIED while disarmed, take-off to MIS_TAKEOFF_ALT
    (2.5 m) whatever is asked (3 m), homes where the vehicles booted, a gripper ACK that only
    says the actuator moved. Start-up waits for readiness, retries with back-off, takes off
    without Hold on PX4, and accepts the autopilot's own take-off height; the site origin and
    the grasp sensor do the rest."""
    log = EventLog()
    from skymason.vehicles.flight_profile import FlightProfile

    cfg = MissionConfig(uavs=2, max_mission_s=60.0)
    async with fleet_for(cfg, fail_prob=0.0, seed=2, autopilot=autopilot, profile="strict") as fleet:
        r = await fly(cfg, fleet.connection_strings, origin=fleet.site_origin, speedup=SPEEDUP, log=log,
                      profile=FlightProfile(grasp="sensor", gripper_offset_m=0.3))
        placed = [e["brick"] for e in log if e["event"] == "place_ok"]
        assert len(placed) >= 3 and {e["uav"] for e in log if e["event"] == "place_ok"} == {1, 2}
        assert set(placed) <= fleet.site.placed_brick_ids()
        assert not r.complete or r.end_reason == "complete"


@pytest.mark.asyncio
async def test_strict_start_up_gives_up_with_the_autopilots_words():
    """Never armable within the readiness time-out: one clear error naming the refusal and
    the autopilot's STATUSTEXT, not a hang."""
    async with fleet_for(BY_HAND, profile="strict", armable_after_s=1e9) as fleet:
        clock = Clock(SPEEDUP)
        async with MavlinkLink(fleet.connection_strings[0], clock) as link:
            v = MavlinkVehicle(link, 1, ready_timeout_s=6.0)
            with pytest.raises(VehicleError, match="pre-arm checks to pass"):
                await v.start()


def test_a_duplicate_system_id_is_refused_with_both_addresses():
    async def go():
        clock = Clock()
        link = MavlinkLink("udpin:127.0.0.1:0", clock)
        hb = _heartbeat_bytes(1)
        link._feed(hb, ("127.0.0.1", 15001))
        link._feed(hb, ("127.0.0.1", 15002))
        with pytest.raises(VehicleError, match=r"two vehicles answer as system id 1 \(127.0.0.1:15001 and 127.0.0.1:15002\)"):
            await MavlinkVehicle(link, 1).start()
    asyncio.run(go())


def test_two_vehicles_with_one_id_behind_one_address_are_refused_by_their_boot_clocks():
    """A router or a radio puts every vehicle behind one address: the interleaved boot clocks
    of their position telemetry still tell two autopilots answering as one system id."""
    async def go():
        clock = Clock()
        link = MavlinkLink("udpin:127.0.0.1:0", clock)
        mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        addr = ("127.0.0.1", 15001)
        link._feed(_heartbeat_bytes(1), addr)
        for k in range(12):
            boot_ms = 1000 + 100 * (k // 2) + (6000 if k % 2 else 0)  # two autopilots booted 6 s apart
            link._feed(mav.global_position_int_encode(boot_ms, 473977420, 85455940, 488000, 0, 0, 0, 0, 0).pack(mav), addr)
        v = MavlinkVehicle(link, 1, origin=GeoOrigin(47.397742, 8.545594, 488.0))
        with pytest.raises(VehicleError, match=r"two vehicles answer as system id 1 \(their position telemetry carries "
                                               r"two boot clocks\)"):
            await v._watch_for_duplicates()
    asyncio.run(go())


def test_flavour_from_the_heartbeat():
    from skymason.vehicles.startup import flavour_of

    assert flavour_of(mavlink2.MAV_AUTOPILOT_PX4) == "px4"
    assert flavour_of(mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA) == "ardupilot"
    assert flavour_of(mavlink2.MAV_AUTOPILOT_GENERIC) == "generic"


@pytest.mark.asyncio
@pytest.mark.parametrize("backend", ["mavlink", "mavsdk"])
async def test_grasp_sensor_tells_the_truth_where_the_ack_only_says_the_actuator_moved(backend):
    """The strict mock ACKs every DO_GRIPPER ACCEPTED (as PX4/ArduPilot: the actuator moved)
    and tells the grasp only by its GRASP sensor. With --grasp sensor the failed grasps (p =
    0.3) are seen and retried, and every brick reported placed is on the mock's wall."""
    from skymason.vehicles.flight_profile import FlightProfile

    log = EventLog()
    r, mock = await demo(MissionConfig(uavs=2, seed=5, fail_prob=0.3, max_mission_s=70.0), backend=backend,
                         speedup=SPEEDUP, log=log, mock_profile="strict", profile=FlightProfile(grasp="sensor", gripper_offset_m=0.3))
    placed = [e["brick"] for e in log if e["event"] == "place_ok"]
    assert len(placed) >= 3 and sum(u.pick_fails for u in r.per_uav) > 0
    assert len(set(placed)) == len(placed) and mock["site_placed"] >= len(placed) - 1


@pytest.mark.asyncio
async def test_a_gripper_that_always_fails_ends_in_a_clear_give_up():
    """ArduPilot with its gripper disabled answers every DO_GRIPPER FAILED: each UAV gives up
    after --max-attempts grasps, goes home, and the mission ends saying so (no endless loop)."""
    log = EventLog()
    cfg = MissionConfig(uavs=2, max_attempts=4, max_mission_s=120.0)
    async with fleet_for(cfg, fail_prob=1.0, seed=1, autopilot="ardupilot") as fleet:
        r = await fly(cfg, fleet.connection_strings, origin=fleet.site_origin,
                      speedup=SPEEDUP, log=log)
    assert not r.complete and r.end_reason == "all UAVs lost"
    assert sorted(e["uav"] for e in log.of("gave_up")) == [1, 2]
    assert all(u.pick_fails == 4 for u in r.per_uav)


@pytest.mark.asyncio
async def test_communication_less_without_a_site_source_is_a_set_up_error():
    """A vehicle that cannot show the construction (here a mock with another site) stops the
    communication-less strategy before the mission with one clear error, not 'all UAVs lost'."""
    async with MockFleet(n=2, speedup=SPEEDUP) as fleet:  # an empty site: 0 slots, not icuas2020's 23
        with pytest.raises(MissionSetupError, match=r"communication-less strategy needs to observe the construction.*"
                                                    r"UAV\(s\) 1, 2"):
            await fly(MissionConfig(uavs=2, strategy="decentralized"), fleet.connection_strings, origin=fleet.site_origin, speedup=SPEEDUP)


@pytest.mark.asyncio
@pytest.mark.parametrize("backend", ["mavlink", "mavsdk"])
async def test_one_site_frame_for_vehicles_whose_homes_are_apart(backend):
    """The strict mock puts each vehicle's HOME_POSITION where it booted (2 m apart). Given the
    site origin, every vehicle flies in that one frame: each brick lands in its slot."""
    from skymason.vehicles.flight_profile import FlightProfile

    log = EventLog()
    r, mock = await demo(MissionConfig(uavs=2, seed=3, fail_prob=0.0, max_mission_s=50.0), backend=backend,
                         speedup=SPEEDUP, log=log, mock_profile="strict", profile=FlightProfile(grasp="sensor", gripper_offset_m=0.3))
    placed = [e["brick"] for e in log if e["event"] == "place_ok"]
    assert len(placed) >= 3 and mock["site_dropped"] == 0 and set(placed) <= set(range(1, 24))
    assert r.extra["site_origin_from"] == "option"


@pytest.mark.asyncio
async def test_without_an_origin_uav_1s_home_is_everybodys_frame():
    cfg = MissionConfig(uavs=2, max_mission_s=5.0)
    async with fleet_for(cfg, profile="strict") as fleet:
        r = await fly(cfg, fleet.connection_strings, speedup=SPEEDUP)
        home1 = fleet.vehicles[0]._homemsg
        assert r.extra["site_origin_from"] == "UAV 1 home"
        lat, lon, alt = r.extra["site_origin"]
        assert (round(lat * 1e7), round(lon * 1e7)) == (home1.latitude, home1.longitude)


def test_a_grasp_below_the_minimum_clearance_is_refused():
    from skymason.planner.geometry import Ned
    from skymason.vehicles.flight_profile import FlightProfile, grasp_point

    p = FlightProfile(gripper_offset_m=0.3, min_clearance_m=0.4)
    assert grasp_point(p, Ned(1.0, 2.0, -0.2), 0.0, 1) == Ned(1.0, 2.0, pytest.approx(-0.5))
    with pytest.raises(VehicleError, match=r"UAV 1: the grasp would bring the vehicle 0.40 m above the ground, below its "
                                           r"minimum clearance 0.5 m"):
        grasp_point(FlightProfile(gripper_offset_m=0.2, min_clearance_m=0.5), Ned(0.0, 0.0, -0.2), 0.0, 1)


@pytest.mark.asyncio
@pytest.mark.parametrize("confirm", [False, True])
async def test_a_grasp_sensor_that_lies_once(confirm):
    """UAV 1's first grab fails, and the GRASP sensor says it holds a brick (once). Trusting it,
    the UAV 'places' a brick that is not there; with --confirm-place the site observation
    catches it and another brick is fetched: every brick reported placed is on the wall."""
    from skymason.vehicles.flight_profile import FlightProfile

    log = EventLog()
    cfg = MissionConfig(uavs=1, seed=SEED_FIRST_GRAB_FAILS, max_mission_s=90.0, confirm_place=confirm)
    # the 2nd gripper command is the first grab: the strict mock's ACK does not report grasps
    # (SKM_GRASP_ACK = 0), so the adapter first opens the gripper, which may be closed
    async with fleet_for(cfg, fail_prob=0.5, seed=SEED_FIRST_GRAB_FAILS, profile="strict", grasp_sensor_lies_at=2) as fleet:
        await fly(cfg, fleet.connection_strings, speedup=SPEEDUP, log=log, origin=fleet.site_origin,
                  profile=FlightProfile(grasp="sensor", gripper_offset_m=0.3))
        reported = {e["brick"] for e in log if e["event"] == "place_ok"}
        on_the_wall = fleet.site.placed_brick_ids()
    assert log.of("pick_ok")[0]["attempt"] == 1  # the lie: the failed first grab passed for a success
    if confirm:
        assert reported and reported <= on_the_wall
        assert any(e.get("reason") == "place not confirmed by the site observation" for e in log.of("dropped"))
    else:
        assert reported - on_the_wall  # a brick reported placed that is not there


SEED_FIRST_GRAB_FAILS = 0


@pytest.mark.asyncio
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_the_vehicles_own_cruise_speed_sets_the_flight_budgets(autopilot):
    async with fleet_for(BY_HAND, autopilot=autopilot, horizontal_speed_m_s=1.2) as fleet:
        async with MavlinkLink(fleet.connection_strings[0], Clock(SPEEDUP)) as link:
            v = MavlinkVehicle(link, 1)
            await v.start()
            assert v.vehicle_speed_m_s == pytest.approx(1.2, abs=1e-3) and v.expected_speed_m_s == pytest.approx(1.2, abs=1e-3)

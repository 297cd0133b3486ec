"""The MAVSDK 4 vehicle adapter against the mock autopilot, over UDP loopback."""

from __future__ import annotations

import asyncio
import subprocess
import sys
import textwrap
import threading
import time

import pytest

pytest.importorskip("mavsdk")

from mavsdk.plugins.action import ActionError, ActionResult  # noqa: E402
from mavsdk.plugins.gripper import GripperResult  # noqa: E402
from mavsdk.plugins.mavlink_direct import MavlinkDirectError, MavlinkDirectResult  # noqa: E402

from skymason.vehicles.geo import DEFAULT_HOME, GeoOrigin, ned_to_global  # noqa: E402
from skymason.mock_autopilot.udp import free_udp_ports  # noqa: E402
from skymason.mission.config import MissionConfig  # noqa: E402
from skymason.mission.events import EventLog  # noqa: E402
from skymason.mission.runner import run_mission  # noqa: E402
from skymason.planner.assembly_graph import AssemblyGraph  # noqa: E402
from skymason.planner.geometry import Ned  # noqa: E402
from skymason.planner.library import load_structure  # noqa: E402
from skymason.vehicles.base import CommandRejected, VehicleError, VehicleLost  # noqa: E402
from skymason.vehicles.clock import Clock  # noqa: E402
from skymason.vehicles.mavlink_actions import GRIPPER_ACTION_GRAB, GRIPPER_ACTION_RELEASE  # noqa: E402
from skymason.vehicles.grasp import gripper_outcome  # noqa: E402
from skymason.vehicles.mavsdk_connection import (  # noqa: E402
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_UNSUPPORTED,
    default_mavsdk_timeout,
    gripper_result_to_mav_result,
    ned_to_goto,
    position_to_ned,
)
from skymason.vehicles.mavsdk_vehicle import MavsdkVehicle, connect_mavsdk_fleet  # noqa: E402
from tests.helpers import mission_fleet  # noqa: E402

SPEEDUP = 30.0
S = load_structure("icuas2020")
IDS = [b.id for b in S.bricks]


def fleet_for(cfg, **kw):
    """The mock fleet ``cfg``'s mission flies on: laid out by its deconfliction plan (the
    default path: the plan's pads and spawns), or the old line behind the stock when ``cfg``
    says ``deconflict=False``."""
    return mission_fleet(cfg, speedup=kw.pop("speedup", SPEEDUP), **kw)


# Vehicles driven by hand, no mission: what is tested (a lost link, the gripper, a shared
# connection, the cruise speed, duplicate ids) has nothing to do with separation, and they fly
# to the stock point and pick there themselves, so the old undeconflicted layout (no pick
# pads), asked for explicitly.
BY_HAND = MissionConfig(uavs=1, deconflict=False)


def on_the_wall(log):
    """Brick ids in placement order; a brick placed by a UAV lost before it could say so is
    ``found_placed`` by another one."""
    return [e["brick"] for e in log if e["event"] in ("place_ok", "found_placed")]


def assert_built_once_in_order(log, site):
    order = on_the_wall(log)
    assert sorted(order) == sorted(IDS)  # every brick exactly once
    assert AssemblyGraph(S).is_order_valid(order)  # never before its dependencies
    assert site.placed_brick_ids() == set(IDS)


def assert_only_cut_off_releases_unlogged(log, site, placed):
    """A mission ended by its time limit may cancel a UAV between the mock's release and the
    ``place_ok`` event: such a brick must be the one that UAV was placing when time ran out."""
    for b in site.placed_brick_ids() - set(placed):
        [last] = [e for e in log if e.get("brick") == b][-1:]
        assert last["event"] in ("at_wall", "releasing", "place_fail"), last


async def close_all(vs):
    for v in vs:
        await v.close()


def no_mavsdk_threads():
    return not [t for t in threading.enumerate() if t.name.startswith("mavsdk")]


# -- missions ----------------------------------------------------------------------------------
@pytest.mark.asyncio
async def test_full_mission_three_px4_vehicles_over_udp():
    log = EventLog()
    cfg = MissionConfig(uavs=3)
    async with fleet_for(cfg, fail_prob=0.25, seed=1) as fleet:
        clock = Clock(SPEEDUP)
        vs = await connect_mavsdk_fleet(fleet.mavsdk_connection_strings, clock, origin=fleet.site_origin, site_bricks=IDS)
        try:
            t0 = time.perf_counter()
            r = await run_mission(cfg, vehicles=vs, clock=clock, log=log)
            wall = time.perf_counter() - t0
        finally:
            await close_all(vs)
        assert r.complete, r.end_reason
        assert_built_once_in_order(log, fleet.site)
        assert sum(u.pick_fails for u in r.per_uav) > 0  # p = 0.25 on the mock
        assert {e["uav"] for e in log if e["event"] == "place_ok"} == {1, 2, 3}
        assert wall < 30.0 and r.makespan_s / wall > 0.5 * SPEEDUP, (wall, r.makespan_s)
        assert [v.flavour for v in vs] == ["px4"] * 3
    assert no_mavsdk_threads()


@pytest.mark.asyncio
async def test_ardupilot_flavour_short_mission():
    log = EventLog()
    # 80 s, not 60: deconflicted (the default), each visit to the wall waits for its grant and
    # leaves back to the pad, ~25 s a brick here against ~17 s undeconflicted; 60 s placed 3
    cfg = MissionConfig(uavs=2, max_mission_s=80.0)
    async with fleet_for(cfg, fail_prob=0.1, seed=2, autopilot="ardupilot") as fleet:
        clock = Clock(SPEEDUP)
        vs = await connect_mavsdk_fleet(fleet.mavsdk_connection_strings, clock, origin=fleet.site_origin, site_bricks=IDS)
        try:
            r = await run_mission(cfg, vehicles=vs, clock=clock, log=log)
        finally:
            await close_all(vs)
        assert [v.flavour for v in vs] == ["ardupilot"] * 2
        assert fleet.vehicle(1).mode.name in ("GUIDED", "RTL", "LAND")
        placed = on_the_wall(log)
        assert len(placed) >= 4 and {e["uav"] for e in log if e["event"] == "place_ok"} == {1, 2}
        assert len(set(placed)) == len(placed) and set(placed) <= fleet.site.placed_brick_ids()
        assert_only_cut_off_releases_unlogged(log, fleet.site, placed)
        assert AssemblyGraph(S).is_order_valid(placed)
        assert r.end_reason.startswith("time limit")


@pytest.mark.asyncio
async def test_crash_in_a_mission_is_reported_lost_and_the_task_reallocated():
    log = EventLog()
    cfg = MissionConfig(uavs=3)
    async with fleet_for(cfg, fail_prob=0.0, seed=2) as fleet:
        clock = Clock(SPEEDUP)
        vs = await connect_mavsdk_fleet(fleet.mavsdk_connection_strings, clock, origin=fleet.site_origin, site_bricks=IDS)
        crash_at = {}
        assigned = asyncio.Event()  # UAV 2 holds a task (a crash of an idle UAV re-allocates nothing)
        log.listeners.append(lambda rec: assigned.set() if rec["event"] == "assigned" and rec["uav"] == 2 else None)

        async def crash_later():
            await clock.sleep(25.0)
            assigned.clear()
            await assigned.wait()  # its next task, on its way to the stock
            await clock.sleep(1.0)
            crash_at["t"] = clock.now()
            fleet.crash(2)

        killer = asyncio.ensure_future(crash_later())
        try:
            r = await run_mission(cfg, vehicles=vs, clock=clock, log=log)
            await killer
        finally:
            killer.cancel()
            await close_all(vs)
    assert r.complete and r.per_uav[1].lost and not r.per_uav[0].lost and not r.per_uav[2].lost
    [lost] = [e for e in log if e["event"] == "lost"]
    assert lost["uav"] == 2 and "UAV 2" in lost["reason"]
    assert 0 <= lost["t"] - crash_at["t"] <= vs[1].link_timeout_s + 3.0  # noticed within a few scaled seconds
    assert r.reallocations >= 1 and any(e["event"] == "reallocated" and e["reason"] == "lost" for e in log)
    assert_built_once_in_order(log, fleet.site)


@pytest.mark.asyncio
# It used to fail about 1 run in 10 of the full suite on this 2-core machine: at 10 % loss a
# release whose every ACK resend was lost was counted as a drop. Lost ACKs are now told apart
# from failed actions (confirmation counted up over all resends of a command, the mock's
# per-(sender, command) answer cache; tests/test_hostile_links.py). The reruns stay for
# timing under load only.
@pytest.mark.flaky(reruns=2)
async def test_lossy_link_no_false_drops():
    """10 % packet loss each way: a gripper command whose ACK was lost is resent with
    ``confirmation`` counted up, so the mock does not execute it twice (a second release of a
    placed brick would be DENIED: a brick wrongly reported fallen, and its slot never done)."""
    log = EventLog()
    cfg = MissionConfig(uavs=2, max_mission_s=80.0)
    async with fleet_for(cfg, fail_prob=0.0, seed=5, packet_loss_pct=10.0) as fleet:
        clock = Clock(SPEEDUP)
        vs = await connect_mavsdk_fleet(fleet.mavsdk_connection_strings, clock, origin=fleet.site_origin, site_bricks=IDS)
        try:
            r = await run_mission(cfg, vehicles=vs, clock=clock, log=log)
        finally:
            await close_all(vs)
        placed = on_the_wall(log)
        assert len(placed) >= 4 and len(set(placed)) == len(placed)
        assert r.dropped_bricks == 0 and fleet.site.dropped_bricks == 0  # p = 0: nothing may fall
        assert_only_cut_off_releases_unlogged(log, fleet.site, placed)


@pytest.mark.asyncio
async def test_decentralized_strategy_observes_the_site_through_tunnel():
    log = EventLog()
    cfg = MissionConfig(uavs=2, strategy="decentralized", max_mission_s=45.0)
    async with fleet_for(cfg, fail_prob=0.0, seed=3) as fleet:
        clock = Clock(SPEEDUP)
        vs = await connect_mavsdk_fleet(fleet.mavsdk_connection_strings, clock, origin=fleet.site_origin, site_bricks=IDS)
        try:
            await run_mission(cfg, vehicles=vs, clock=clock, log=log)
        finally:
            await close_all(vs)
        placed = on_the_wall(log)
        assert placed and len(set(placed)) == len(placed) and set(placed) <= fleet.site.placed_brick_ids()
        assert_only_cut_off_releases_unlogged(log, fleet.site, placed)


# -- single vehicle ------------------------------------------------------------------------------
@pytest.mark.asyncio
async def test_crashed_vehicle_raises_vehicle_lost_from_the_current_action():
    async with fleet_for(BY_HAND) as fleet:
        clock = Clock(SPEEDUP)
        [v] = await connect_mavsdk_fleet(fleet.mavsdk_connection_strings, clock, origin=fleet.site_origin, site_bricks=IDS)
        try:
            await v.start()
            assert (await v.health()).alive and (await v.health()).armed
            assert v.position.down_m == pytest.approx(-v.flight_alt_m, abs=v.arrival_tolerance_m)
            fly = asyncio.ensure_future(v.fly_to(S.stock.above(3.0)))
            await clock.sleep(1.0)
            fleet.crash(1)
            t = clock.now()
            with pytest.raises(VehicleLost, match="UAV 1"):
                await fly
            assert clock.now() - t <= v.link_timeout_s + 3.0
            h = await v.health()
            assert not h.alive and h.position is not None
            with pytest.raises(VehicleLost):
                await v.observe_site()
        finally:
            await v.close()
    assert no_mavsdk_threads()


@pytest.mark.asyncio
async def test_pick_place_observe_and_a_denied_release_through_the_adapter():
    async with fleet_for(BY_HAND, fail_prob=0.0) as fleet:
        clock = Clock(SPEEDUP)
        [v] = await connect_mavsdk_fleet(fleet.mavsdk_connection_strings, clock, origin=fleet.site_origin, site_bricks=IDS)
        try:
            await v.start()
            assert v.origin == pytest.approx(DEFAULT_HOME, abs=1e-4)
            assert await v.observe_site() == frozenset()
            hover = S.stock.above(2.0)
            await v.fly_to(hover, precise=True)  # (transit points use GPS-grade 0.5 m / 0.3 m)
            assert v.position.horizontal_distance_to(hover) <= 0.2 and abs(v.position.down_m - hover.down_m) <= 0.05
            m = fleet.vehicle(1).position  # the mock's truth agrees with the adapter's NED
            assert Ned(*m).distance_to(v.position) < 0.05
            b = S.brick(IDS[0])
            assert await v.pick(b, S.stock)
            assert (await v.health()).holding_brick and fleet.vehicle(1).holding_brick
            # climbed back: a point of transit, reached within the transit tolerances
            assert v.position.horizontal_distance_to(hover) <= v.arrival_tolerance_m + 0.05
            assert abs(v.position.down_m - hover.down_m) <= v.vertical_tolerance_m + 0.05
            await v.fly_to(S.safe_point(b))
            assert await v.place(b)
            assert not (await v.health()).holding_brick
            assert await v.observe_site() == {b.id}
            assert fleet.site.placed_brick_ids() == {b.id}
            # the same slot again: the mock DENIES the release and the brick falls
            await v.fly_to(hover)
            assert await v.pick(b, S.stock)
            assert not await v.place(b)
            assert not (await v.health()).holding_brick and not fleet.vehicle(1).holding_brick
            assert fleet.site.dropped_bricks == 1
        finally:
            await v.close()


@pytest.mark.asyncio
async def test_gripper_plugin_mode_cannot_see_a_fallen_brick():
    """``gripper="plugin"``: MAVSDK's Gripper plugin works, but reports the DENIED release
    of a filled slot as FAILED, so the adapter believes the brick is still held."""
    async with fleet_for(BY_HAND, fail_prob=0.0) as fleet:
        clock = Clock(SPEEDUP)
        [v] = await connect_mavsdk_fleet(fleet.mavsdk_connection_strings, clock, origin=fleet.site_origin, site_bricks=IDS, gripper="plugin")
        try:
            await v.start()
            b = S.brick(IDS[0])
            await v.fly_to(S.stock.above(2.0))
            assert await v.pick(b, S.stock)
            await v.fly_to(S.safe_point(b))
            assert await v.place(b) and fleet.site.placed_brick_ids() == {b.id}
            assert await v.pick(b, S.stock)
            assert not await v.place(b)
            assert not fleet.vehicle(1).holding_brick and (await v.health()).holding_brick  # the limitation
        finally:
            await v.close()


@pytest.mark.asyncio
async def test_lost_gripper_acks_are_resent_not_executed_twice(monkeypatch):
    """The first COMMAND_ACK of every DO_GRIPPER is lost: the adapter resends with
    ``confirmation`` 1 and the mock answers from its cache instead of releasing again."""
    from skymason.mock_autopilot.vehicle import MockVehicle

    executed, dropped = [], []
    ack = MockVehicle._ack

    def lossy_ack(self, command, result, src):
        if command == 211 and len(dropped) < len(executed):
            dropped.append(result)
            return
        ack(self, command, result, src)

    command = MockVehicle._command

    def counting_command(self, cmd, p, *a):
        if cmd == 211:
            executed.append(p[1])
        return command(self, cmd, p, *a)

    monkeypatch.setattr(MockVehicle, "_ack", lossy_ack)
    monkeypatch.setattr(MockVehicle, "_command", counting_command)
    async with fleet_for(BY_HAND, fail_prob=0.0) as fleet:
        clock = Clock(SPEEDUP)
        [v] = await connect_mavsdk_fleet(fleet.mavsdk_connection_strings, clock, origin=fleet.site_origin, site_bricks=IDS)
        try:
            await v.start()
            b = S.brick(IDS[0])
            await v.fly_to(S.stock.above(2.0))
            assert await v.pick(b, S.stock)
            await v.fly_to(S.safe_point(b))
            assert await v.place(b)
        finally:
            await v.close()
        assert executed == [1.0, 0.0] and dropped == [0, 0]  # grab and release executed once each
        assert fleet.site.placed_brick_ids() == {b.id} and fleet.site.dropped_bricks == 0


@pytest.mark.asyncio
async def test_two_vehicles_on_one_url_share_one_mavsdk_instance():
    async with fleet_for(MissionConfig(uavs=2, deconflict=False), shared_port=True) as fleet:  # by hand (BY_HAND)
        clock = Clock(SPEEDUP)
        [url] = set(fleet.mavsdk_connection_strings)
        vs = await connect_mavsdk_fleet([url, url], clock, site_bricks=IDS, origin=fleet.site_origin)
        try:
            assert vs[0].conn is vs[1].conn
            await asyncio.gather(*(v.start() for v in vs))
            targets = [S.stock.above(3.0), S.stock.above(3.0).with_down(-4.0)]
            targets[1] = Ned(targets[1].north_m - 2.0, targets[1].east_m, targets[1].down_m)
            await asyncio.gather(*(v.fly_to(t, precise=True) for v, t in zip(vs, targets)))
            for k, t in enumerate(targets, 1):
                assert Ned(*fleet.vehicle(k).position).distance_to(t) < 0.25
            # MAVSDK sends each packet to both vehicle sockets; the shared-port bus delivers it once,
            # so a gripper command is executed once: grab, then place the brick
            b = S.brick(2)
            await vs[0].fly_to(S.stock.above(2.0))
            assert await vs[0].pick(b, S.stock)
            await vs[0].fly_to(S.safe_point(b))
            assert await vs[0].place(b)
            assert fleet.site.placed_brick_ids() == {b.id} and fleet.site.dropped_bricks == 0
        finally:
            await close_all(vs)
        assert vs[0].conn._mavsdk is None  # the last user destroyed it


@pytest.mark.asyncio
async def test_no_vehicle_and_bad_url_are_clear_errors():
    clock = Clock(100.0)
    [port] = free_udp_ports(1, "127.0.0.1")
    [v] = await connect_mavsdk_fleet([f"udpin://127.0.0.1:{port}"], clock, site_bricks=IDS, connect_timeout_s=20.0)
    try:
        with pytest.raises(VehicleLost, match="no autopilot with system id 1"):
            await v.start()
    finally:
        await v.close()
    with pytest.raises(VehicleError, match="UAV 1: cannot open MAVSDK connection"):
        await connect_mavsdk_fleet(["nonsense://x"], clock, site_bricks=IDS)


def test_interpreter_exits_promptly_without_close():
    """A vehicle left open at exit: MAVSDK's atexit hook and the idle pool let the process end."""
    code = textwrap.dedent("""
        import asyncio
        from skymason.mock_autopilot.fleet import MockFleet
        from skymason.vehicles.clock import Clock
        from skymason.vehicles.mavsdk_vehicle import connect_mavsdk_fleet

        async def main():
            fleet = await MockFleet(1, speedup=30).start()
            [v] = await connect_mavsdk_fleet(fleet.mavsdk_connection_strings, Clock(30), site_bricks=[], origin=fleet.site_origin)
            await v.start()
            print("started", v.flavour)

        asyncio.run(main())
    """)
    t = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "started px4" in p.stdout
    assert time.perf_counter() - t < 30.0


# -- unit level ------------------------------------------------------------------------------------
def test_ned_global_round_trip_and_known_offsets():
    origin = GeoOrigin(47.397742, 8.545594, 488.0)
    lat, lon, alt = ned_to_goto(origin, Ned(0.0, 0.0, -3.0))
    assert (lat, lon, alt) == pytest.approx((47.397742, 8.545594, 491.0))
    lat, lon, alt = ned_to_goto(origin, Ned(10.0, 0.0, 0.0))
    assert lat - origin.lat_deg == pytest.approx(10.0 / 6371000.0 * 180 / 3.141592653589793, rel=1e-3)
    assert lon == pytest.approx(origin.lon_deg, abs=1e-12) and alt == pytest.approx(488.0)
    for p in (Ned(3.5, -7.25, -2.0), Ned(-40.0, 25.0, -0.4), Ned(0.0, 0.0, 0.0)):
        back = position_to_ned(origin, *ned_to_goto(origin, p))
        assert back.distance_to(p) < 1e-6
    # same conversion as the mock's own
    g = ned_to_global(origin, (1.0, 2.0, -3.0))
    assert ned_to_goto(origin, Ned(1.0, 2.0, -3.0)) == pytest.approx((g.lat_deg, g.lon_deg, g.alt_m))


def test_gripper_result_mapping():
    G, R = GRIPPER_ACTION_GRAB, GRIPPER_ACTION_RELEASE
    assert gripper_outcome(G, MAV_RESULT_ACCEPTED, False) == (True, True)
    assert gripper_outcome(G, MAV_RESULT_FAILED, False) == (False, False)
    assert gripper_outcome(G, MAV_RESULT_DENIED, False) == (False, False)  # outside the stock zone
    assert gripper_outcome(R, MAV_RESULT_ACCEPTED, True) == (True, False)  # placed
    assert gripper_outcome(R, MAV_RESULT_FAILED, True) == (False, True)  # still held: retry the place
    assert gripper_outcome(R, MAV_RESULT_DENIED, True) == (False, False)  # fell: fetch another
    assert gripper_outcome(R, MAV_RESULT_UNSUPPORTED, True) == (False, False)
    assert gripper_outcome(R, MAV_RESULT_FAILED, False) == (False, False)
    with pytest.raises(ValueError):
        gripper_outcome(7, MAV_RESULT_ACCEPTED, False)
    # MAVSDK's Gripper plugin folds FAILED and DENIED into FAILED: taken as FAILED
    assert gripper_result_to_mav_result(GripperResult.SUCCESS) == MAV_RESULT_ACCEPTED
    assert gripper_result_to_mav_result(GripperResult.FAILED) == MAV_RESULT_FAILED
    assert gripper_result_to_mav_result(GripperResult.UNSUPPORTED) == MAV_RESULT_UNSUPPORTED
    assert gripper_result_to_mav_result(GripperResult.BUSY) == MAV_RESULT_FAILED  # not executed: still held
    assert gripper_result_to_mav_result(GripperResult.TIMEOUT) is None
    assert gripper_result_to_mav_result(GripperResult.NO_SYSTEM) is None


def test_mavsdk_errors_are_translated():
    v = MavsdkVehicle.__new__(MavsdkVehicle)
    v.uav_id, v._closed = 4, False
    assert isinstance(v._translate(ActionError(ActionResult.TIMEOUT, "arm()"), "arm"), VehicleLost)
    assert isinstance(v._translate(ActionError(ActionResult.NO_SYSTEM, "arm()"), "arm"), VehicleLost)
    e = v._translate(ActionError(ActionResult.COMMAND_DENIED, "arm()"), "arm")
    assert isinstance(e, CommandRejected) and "UAV 4: arm rejected (COMMAND_DENIED)" in str(e)
    assert isinstance(v._translate(MavlinkDirectError(MavlinkDirectResult.TIMEOUT, "send_command()"), "grab"), VehicleLost)
    e = v._translate(MavlinkDirectError(MavlinkDirectResult.INVALID_MESSAGE, "send_command()"), "grab")
    assert type(e) is VehicleError


def test_mavsdk_wall_timeout_follows_the_speedup():
    assert default_mavsdk_timeout(1.5, Clock(1.0)) == 0.5
    assert default_mavsdk_timeout(1.5, Clock(5.0)) == pytest.approx(0.3)
    assert default_mavsdk_timeout(1.5, Clock(30.0)) == pytest.approx(0.05)
    assert default_mavsdk_timeout(1.5, Clock(100.0)) == 0.05


@pytest.mark.asyncio
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_strict_start_up_on_mavsdk(autopilot):
    """The strict mock profile (not armable for 3 s, modes denied while disarmed, take-off to
    MIS_TAKEOFF_ALT whatever is asked): MAVSDK's start-up retries, skips Hold, arms before
    GUIDED where it must, accepts the autopilot's take-off height, and flies the mission."""
    log = EventLog()
    cfg = MissionConfig(uavs=2, max_mission_s=60.0)
    async with fleet_for(cfg, fail_prob=0.0, seed=4, autopilot=autopilot, profile="strict") as fleet:
        clock = Clock(SPEEDUP)
        vs = await connect_mavsdk_fleet(fleet.mavsdk_connection_strings, clock, origin=fleet.site_origin, site_bricks=IDS, grasp="sensor", gripper_offset_m=0.3)
        try:
            await run_mission(cfg, vehicles=vs, clock=clock, log=log)
        finally:
            await close_all(vs)
        placed = on_the_wall(log)
        assert len(placed) >= 3 and {e["uav"] for e in log if e["event"] == "place_ok"} == {1, 2}
        assert set(placed) <= fleet.site.placed_brick_ids()
    assert no_mavsdk_threads()


@pytest.mark.asyncio
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
async def test_the_vehicles_own_cruise_speed_sets_the_flight_budgets(autopilot):
    """MPC_XY_CRUISE (PX4) or WPNAV_SPEED (ArduPilot, cm/s), read with MAVSDK's Param plugin."""
    async with fleet_for(BY_HAND, autopilot=autopilot, horizontal_speed_m_s=1.2) as fleet:
        [v] = await connect_mavsdk_fleet(fleet.mavsdk_connection_strings, Clock(SPEEDUP), origin=fleet.site_origin,
                                         site_bricks=IDS)
        try:
            await v.start()
            assert v.vehicle_speed_m_s == pytest.approx(1.2, abs=1e-3)
            assert v.expected_speed_m_s == pytest.approx(1.2, abs=1e-3)
        finally:
            await v.close()


@pytest.mark.asyncio
async def test_two_autopilots_with_one_system_id_are_refused():
    """Two mock processes both at system id 1, sending to one MAVSDK port. MAVSDK does not
    say who sent what; their two boot clocks in the position telemetry do: a clear refusal."""
    from skymason.mock_autopilot.udp import free_udp_ports

    [port] = free_udp_ports(1)
    async with fleet_for(BY_HAND, client_port_base=port) as first:
        await asyncio.sleep(0.3)  # booted 0.3 s (9 mission s) apart
        async with fleet_for(BY_HAND, client_port_base=port):
            [v] = await connect_mavsdk_fleet([f"udpin://127.0.0.1:{port}"], Clock(SPEEDUP), origin=first.site_origin,
                                             site_bricks=IDS)
            try:
                with pytest.raises(VehicleError, match=r"two vehicles answer as system id 1 \(their position telemetry "
                                                       r"carries two boot clocks\); give each vehicle its own id"):
                    await v.start()
                assert not v._armed
            finally:
                await v.close()


@pytest.mark.asyncio
async def test_mavsdk_an_unanswered_parameter_read_on_a_vehicle_heard_from_is_no_parameter_not_a_lost_vehicle():
    """ArduCopter SITL answers no PARAM_REQUEST_READ for a name it lacks (SKM_GRASP_ACK): MAVSDK
    says TIMEOUT, which the adapter translates to VehicleLost; while the vehicle is heard from
    it is only a missing parameter (None); a silent vehicle is still lost."""
    from types import SimpleNamespace

    from skymason.vehicles.base import VehicleLost
    from skymason.vehicles.clock import Clock
    from skymason.vehicles.mavsdk_vehicle import MavsdkVehicle

    v = MavsdkVehicle("udpin://127.0.0.1:0", 1, clock=Clock(1.0))
    v._param = SimpleNamespace(get_param_float=None)

    async def no_answer(what, fn, *args):
        raise VehicleLost(1, f"{what}: no answer (TIMEOUT)")

    v._call = no_answer
    v._last_heard = v.clock.now()
    assert await v._read_param("SKM_GRASP_ACK") is None
    v._last_heard = v.clock.now() - 10 * v.link_timeout_s
    with pytest.raises(VehicleLost, match="no telemetry"):
        await v._read_param("SKM_GRASP_ACK")

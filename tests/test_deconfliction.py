"""Deconfliction (issue 10, 'prevent it'): swept-volume reservations, the site's pick pads,
and missions over MAVLink whose separation the mock autopilot itself watches."""

import math

import pytest
from hypothesis import given, settings, strategies as st

from skymason.mission.config import MissionConfig
from skymason.planner.airspace import AirspacePlan, AirspaceReservations, routes_conflict, segments_conflict
from skymason.planner.errors import StructureError
from skymason.planner.geometry import Ned
from skymason.planner.library import load_structure
from skymason.planner.separation import Separation

SEP = Separation(1.5, 2.0)


def _brute_min(a0, a1, b0, b1, sep, n=60):
    """The least horizontal distance between points of the two segments within the height,
    on an n x n grid of their parameters (and each segment's points against the other's ends)."""
    def at(p, q, f):
        return Ned(p.north_m + f * (q.north_m - p.north_m), p.east_m + f * (q.east_m - p.east_m),
                   p.down_m + f * (q.down_m - p.down_m))
    best = math.inf
    for i in range(n + 1):
        pa = at(a0, a1, i / n)
        for j in range(n + 1):
            pb = at(b0, b1, j / n)
            if abs(pa.down_m - pb.down_m) <= sep.height_m:
                best = min(best, pa.horizontal_distance_to(pb))
    return best


coord = st.floats(-6.0, 6.0)
point = st.builds(Ned, coord, coord, st.floats(-6.0, 0.0))


@settings(max_examples=150, deadline=None, derandomize=True)
@given(a0=point, a1=point, b0=point, b1=point, shape=st.sampled_from(["any", "vertical", "level", "hover"]))
def test_segments_conflict_is_the_exact_swept_volume_test(a0, a1, b0, b1, shape):
    """Against a brute-force grid (which can only miss a conflict, never invent one): they agree
    except within the grid's resolution of the boundary."""
    if shape == "vertical":
        a1 = Ned(a0.north_m, a0.east_m, a1.down_m)
    elif shape == "level":
        b1 = Ned(b1.north_m, b1.east_m, b0.down_m)
    elif shape == "hover":
        b1 = b0
    got = segments_conflict(a0, a1, b0, b1, SEP)
    best = _brute_min(a0, a1, b0, b1, SEP)
    if best < SEP.horizontal_m - 0.05:
        assert got
    elif got and best >= SEP.horizontal_m:  # a conflict the coarse grid missed must show on a fine one
        assert _brute_min(a0, a1, b0, b1, SEP, n=400) < SEP.horizontal_m + 0.05


def test_reservations_are_swept_volumes_that_shrink_as_the_uav_flies():
    r = AirspaceReservations(SEP, margin_m=0.0)
    assert r.request(1, [Ned(0, 0, -3), Ned(20, 0, -3)])  # UAV 1 holds the whole line, whatever its speed
    assert not r.request(2, [Ned(15, -10, -3), Ned(15, 10, -3)])  # crossing it, at any time: refused
    assert r.request(2, [Ned(15, -10, -6), Ned(15, 10, -6)])  # 3 m higher: clear
    r.progress(1, [Ned(18, 0, -3), Ned(20, 0, -3)])  # UAV 1 flew most of it: gives back what is behind
    assert r.request(3, [Ned(10, -10, -3), Ned(10, 10, -3)])  # behind UAV 1 now: granted
    assert not r.request(3, [Ned(19, -10, -3), Ned(19, 10, -3)])  # still ahead of it: refused (UAV 3 keeps its grant)
    assert r.held(3) == (Ned(10, -10, -3), Ned(10, 10, -3))
    r.release(1)
    assert r.held(1) is None and r.request(4, [Ned(20, 0, -3)])
    assert routes_conflict([Ned(0, 0, -1)], [Ned(2.9, 0, -1)], SEP) and not routes_conflict([Ned(0, 0, -1)], [Ned(3.1, 0, -1)], SEP)


def test_the_plan_keeps_its_points_apart_by_the_margin_and_routes_square_legs():
    s = load_structure("mbzirc2020")
    for margin in (0.05, 1.0):
        plan = AirspacePlan(s, 10, SEP, margin_m=margin)
        pts = plan.pads + [plan.spawn(k) for k in range(1, 11)]
        assert min(a.horizontal_distance_to(b) for i, a in enumerate(pts) for b in pts[i + 1:]) >= SEP.horizontal_m + margin
        assert plan.layers == 3 and plan.park_down_m(10) > -30.0  # a few layers, not one per UAV
        start, target = plan.pads[0].above(2.0), s.bricks[-1].pose.position.above(1.0)
        for kind, route in plan.routes(1, start, target):
            assert route[-1] == target
            for p, q in zip([start, *route], route):  # every leg level or vertical: autopilots fly those straight
                assert abs(p.down_m - q.down_m) < 0.06 or p.horizontal_distance_to(q) < 0.06, kind


def test_structure_files_give_pick_pads_and_bad_pads_are_refused(tmp_path):
    from skymason.planner.structure_file import structure_from_dict, structure_to_dict

    d = structure_to_dict(load_structure("icuas2020"))
    d["pads"] = [[-8.0, -3.0, 0.0], [-8.0, 1.0, 0.0], [-8.0, 5.0, 0.0]]
    s = structure_from_dict(d)
    assert AirspacePlan(s, 3, SEP).pads == [Ned(-8.0, -3.0, 0.0), Ned(-8.0, 1.0, 0.0), Ned(-8.0, 5.0, 0.0)]
    assert structure_from_dict(structure_to_dict(s)).pads == s.pads  # round trip
    with pytest.raises(StructureError, match="4 UAVs need 4 pick pads"):
        AirspacePlan(s, 4, SEP)
    d["pads"] = [[-8.0, -3.0, 0.0], [-8.0, -1.0, 0.0]]
    with pytest.raises(StructureError, match="2.00 m apart"):
        AirspacePlan(structure_from_dict(d), 2, SEP)
    d["pads"] = [[-8.0, "x", 0.0]]
    with pytest.raises(StructureError, match="pad 1"):
        structure_from_dict(d)
    d["pads"] = [[0.0, 0.0, 0.0]] * 1001
    with pytest.raises(StructureError, match="at most 1,000"):
        structure_from_dict(d)


def test_the_mock_grabs_at_every_pick_pad():
    import random

    from skymason.mock_autopilot.gripper import Gripper
    from skymason.mock_autopilot.site import Site, SiteSlot

    site = Site([SiteSlot(1, 0.0, 0.0, 0.0)], stock=(-8.0, 1.0, 0.0), pads=[(-8.0, -3.0, 0.0), (-8.0, 5.0, 0.0)])
    for n, e in ((-8.0, 1.0), (-8.0, -3.0), (-8.0, 5.0)):
        g = Gripper(site, 1, fail_prob=0.0, rng=random.Random(0))
        assert g.grab(n, e, -0.1).outcome.name == "GRABBED"
    assert Gripper(site, 1, fail_prob=0.0, rng=random.Random(0)).grab(-8.0, 3.0, -0.1).outcome.name == "NOTHING_TO_GRAB"


# -- over MAVLink: the mock autopilot watches the vehicles' own physics -----------------------
@pytest.mark.timeout(600)  # whole missions over UDP at 20x: 20-50 s idle, more on a loaded machine
@pytest.mark.parametrize("structure,uavs,strategy", [
    ("icuas2020", 10, "centralized"),  # ten UAVs on a wall 2.4 m across
    ("mbzirc2020", 3, "decentralized"),
])
@pytest.mark.asyncio
async def test_deconflicted_missions_over_mavlink_never_lose_separation_as_the_mock_sees_it(structure, uavs, strategy):
    from skymason.mission.mavlink_backend import demo

    r, mock = await demo(MissionConfig(structure=structure, uavs=uavs, strategy=strategy, seed=0, fail_prob=0.25,
                                       deconflict=True), speedup=20.0)
    assert r.complete, r.summary()
    assert mock["separation_losses"] == 0 and mock["min_separation_m"] >= 3.0, mock
    assert mock["site_placed"] == len(load_structure(structure).bricks)


@pytest.mark.timeout(600)
@pytest.mark.asyncio
async def test_the_same_mission_over_mavlink_without_deconfliction_loses_separation():
    from skymason.mission.mavlink_backend import demo

    # deliberately undeconflicted (deconflict is MissionConfig's default): the old layout and
    # free flight, whose separation losses the mock counts
    r, mock = await demo(MissionConfig(structure="icuas2020", uavs=3, seed=0, fail_prob=0.25, deconflict=False), speedup=20.0)
    assert r.complete and mock["separation_losses"] > 0 and mock["min_separation_m"] < 1.0


def test_vehicles_that_start_inside_each_others_volume_are_refused():
    """A UAV started where another's airspace is cannot fly deconflicted: a clear error, not a
    silent loss (e.g. MAVLink vehicles switched on 1 m apart)."""
    from skymason.mission.deconflict import DeconflictedVehicle
    from skymason.mission.events import EventLog
    from skymason.mission.virtual_time import VirtualTimeLoop
    from skymason.vehicles.base import VehicleError
    from skymason.vehicles.clock import Clock
    from skymason.vehicles.simulated import SimulatedSite, SimulatedVehicle

    s = load_structure("icuas2020")
    plan = AirspacePlan(s, 2, SEP)
    res = AirspaceReservations(SEP)
    clock = Clock()
    site = SimulatedSite(s)
    import random
    vs = [DeconflictedVehicle(SimulatedVehicle(k, site, clock, start=Ned(-12.0, float(k), 0.0), rng=random.Random(k)),
                              plan, res, clock, log=EventLog(), park_after_s=2.0) for k in (1, 2)]
    loop = VirtualTimeLoop()
    try:
        loop.run_until_complete(vs[0].start())
        with pytest.raises(VehicleError, match="inside the airspace another UAV holds"):
            loop.run_until_complete(vs[1].start())
    finally:
        loop.close()


def test_the_planner_prefers_slots_clear_of_those_being_worked_on():
    """With spacing_m, the second UAV is given a brick far from the first one's, and a UAV
    that could only queue behind queue_depth others is told to wait."""
    from skymason.planner.assembly_graph import AssemblyGraph
    from skymason.planner.centralized import CentralizedPlanner
    from skymason.planner.durations import DurationModel
    from skymason.planner.messages import Task, TaskRequest, Wait

    s = load_structure("mbzirc2020")
    g = AssemblyGraph(s)
    p = CentralizedPlanner(g, DurationModel(), heuristic="h0", spacing_m=3.0, queue_depth=0, seed=1)
    here = s.stock.above(2.0)
    first = p.handle(TaskRequest(uav=1, position=here), 0.0)
    second = p.handle(TaskRequest(uav=2, position=here), 0.0)
    assert isinstance(first, Task) and isinstance(second, Task)
    a, b = s.brick(first.brick).pose.position, s.brick(second.brick).pose.position
    assert a.horizontal_distance_to(b) >= 3.0
    # 100 m: every slot is near every other; one UAV may queue behind the first, not two
    q = CentralizedPlanner(g, DurationModel(), spacing_m=100.0, queue_depth=1)
    replies = [q.handle(TaskRequest(uav=k, position=here), 0.0) for k in (1, 2, 3)]
    assert [type(r) for r in replies] == [Task, Task, Wait]
    free = CentralizedPlanner(g, DurationModel())  # without spacing_m: geometry is ignored
    assert all(isinstance(free.handle(TaskRequest(uav=k, position=here), 0.0), Task) for k in (1, 2, 3))


# -- the communication-less strategy: lanes and turns, no messages ---------------------------
def test_lanes_are_apart_and_the_holding_altitude_clears_every_approach():
    from skymason.planner.durations import slot_approach
    from skymason.planner.lanes import LanePlan

    for name in ("icuas2020", "mbzirc2020"):
        s = load_structure(name)
        for n, margin in ((3, 0.05), (10, 1.0)):
            plan = LanePlan(s, n, SEP, margin_m=margin)
            across = sorted(plan._across(p) for p in plan.pads)
            assert min(b - a for a, b in zip(across, across[1:])) >= SEP.horizontal_m + margin - 1e-9
            assert all(plan._across(h) == pytest.approx(plan._across(p)) for h, p in zip(plan.holds, plan.pads))
            assert all(slot_approach(b).down_m - plan.hold_down_m >= SEP.height_m + margin for b in s.bricks)
            assert all(plan.in_zone(slot_approach(b)) for b in s.bricks)  # every slot is in the zone...
            assert not any(plan.in_zone(p) for k in range(1, n + 1) for p in (plan.holds[k - 1], plan.pad_hover(k),
                                                                                 plan.spawn(k)))  # ...no lane point is
    with pytest.raises(StructureError, match="too close to the stock"):
        LanePlan(load_structure("mbzirc2020"), 3, Separation(4.0, 2.0), margin_m=1.0)


def test_turns_are_slots_in_turn_and_a_late_clock_keeps_its_turn():
    from skymason.planner.lanes import LanePlan

    plan = LanePlan(load_structure("icuas2020"), 3, SEP, slot_s=1.0)
    assert [plan.turn(1, t) for t in (0.0, 0.1, 0.5, 2.9)] == [0.0, 0.1, 3.0, 3.0]
    assert plan.turn(3, 0.0) == 2.0 and plan.turn(3, 2.2) == 2.2 and plan.turn(3, 2.3) == 5.0
    starts = sorted((plan.turn(k, t), k) for k in (1, 2, 3) for t in (0.0, 3.0, 6.0))
    assert all(b[0] - a[0] >= 0.75 for a, b in zip(starts, starts[1:]))  # decisions never close together


def test_a_uav_stuck_in_the_wall_zone_is_seen_and_waited_out():
    """Without any message: UAV 1 is stopped in the zone by a 40 s outage; UAV 2, on its turns,
    sees it there and waits; no loss, every brick placed once."""
    from skymason.mission.config import OutageSpec
    from skymason.mission.events import EventLog
    from skymason.mission.runner import simulate

    log = EventLog()
    r = simulate(MissionConfig(structure="mbzirc2020", uavs=2, strategy="decentralized", deconflict=True, seed=3,
                               fail_prob=0.0, outages=(OutageSpec(1, 12.0, 40.0),)), log=log)
    assert r.complete and r.separation_losses == 0
    placed = [e["brick"] for e in log if e["event"] == "place_ok"]
    assert len(placed) == len(set(placed)) == 46


def test_a_mavlink_vehicle_never_heard_from_is_seen_nowhere_not_at_the_site_origin():
    """On a resume, a UAV that does not answer has no position telemetry: its placeholder
    position (the site origin) blocked the communication-less lanes' zone for ever (a fault
    campaign mock scenario stalled so). The vehicles' own telemetry, as the lanes' camera,
    leaves it out."""
    from skymason.mission.runner import _telemetry_positions
    from skymason.planner.geometry import Ned

    class Heard:
        uav_id, position, position_known = 1, Ned(3.0, 4.0, -5.0), True

    class NeverHeard:
        uav_id, position, position_known = 2, Ned(0.0, 0.0, 0.0), False

    assert _telemetry_positions([Heard(), NeverHeard()]) == {1: Ned(3.0, 4.0, -5.0)}


def test_two_uavs_never_wait_above_neighbouring_slots_each_in_the_others_way_down():
    """Fault campaign seed 0, scenario 5106 (no fault needed): UAVs 4 and 6 each waited above
    a slot, 3.05 m apart, each one's way down crossing the other's waiting point: both waited
    for ever, and the three UAVs at their holding points behind them. A UAV now goes to wait
    above a slot only where no circle of such waits can close."""
    from skymason.mission.config import MissionConfig
    from skymason.mission.runner import simulate

    r = simulate(MissionConfig(structure="gen:segments=3,layers=4,length=1.8,seed=264", uavs=6, fail_prob=0.25,
                               seed=180706))
    assert r.complete and r.separation_losses == 0, r.end_reason


def test_may_wait_above_refuses_a_circle_and_allows_what_is_clear():
    from skymason.mission.config import MissionConfig
    from skymason.planner.airspace import AirspaceReservations
    from skymason.planner.geometry import Ned
    from skymason.planner.separation import Separation

    cfg = MissionConfig()  # the mission's protected volume
    res = AirspaceReservations(Separation(cfg.separation_m, cfg.separation_height_m))
    a, b = Ned(0.0, 2.9, -4.15), Ned(0.0, 6.5, -4.15)  # apart: both may hold their point
    assert res.request(1, [a]) and res.request(2, [b])
    down_a = [a, Ned(0.0, 4.5, -4.15), Ned(0.0, 4.5, -0.3)]  # its way down passes by b
    down_b = [b, Ned(0.0, 6.5, -1.1), Ned(0.0, 6.5, -0.1)]
    assert res.may_wait_above(1, a, down_a)
    res.above_waits[1] = (a, tuple(down_a))
    assert not res.may_wait_above(2, b, down_b)  # 1's way down and 2's waiting point meet
    far = Ned(0.0, 30.0, -4.15)
    assert res.may_wait_above(2, far, [far, Ned(0.0, 30.0, -0.3)])
    res.release(1)
    assert res.may_wait_above(2, b, down_b)


def test_a_uav_is_not_queued_behind_an_older_request_that_waits_for_its_own_air():
    """UAV 2 (older ticket) waits for a route through where UAV 1 holds; UAV 1's way off
    crosses what 2 waits for. Queued behind 2, 1 could never move, nor 2 then: 1 goes."""
    from skymason.planner.airspace import AirspaceReservations
    from skymason.planner.geometry import Ned

    res = AirspaceReservations()
    p1 = Ned(0.0, 0.0, -4.0)
    assert res.request(1, [p1])
    assert not res.request(2, [Ned(0.0, -20.0, -4.0), Ned(0.0, 20.0, -4.0)], ticket=1.0)  # through p1
    assert res.request(1, [p1, Ned(10.0, 5.0, -4.0)], ticket=2.0)  # younger, and let go

import pytest

from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.centralized import CentralizedPlanner
from skymason.planner.durations import DurationModel
from skymason.planner.errors import PlannerError, UnknownHeuristicError
from skymason.planner.geometry import Ned
from skymason.planner.library import icuas2020
from skymason.planner.messages import Ack, Closed, Dropped, Go, GoHome, Hold, Lost, PlaceCheck, Placed, Task, TaskRequest, Wait
from tests.helpers import G, R, wall

MODEL = DurationModel()


def fig4():
    """Paper Fig. 4: layer 0 = [G G G G] (1..4), layer 1 = [R G G G R] (5..9), layer 2 = [G G G G].
    Closed: 2, 3 and 7; brick 1 is assigned and believed closed at 20 s."""
    s = wall([(0, 0.0, [G, G, G, G]), (1, 0.0, [R, G, G, G, R]), (2, 0.0, [G, G, G, G])])
    g = AssemblyGraph(s)
    p = CentralizedPlanner(g, MODEL, heuristic="h3")
    p.resume(closed={2, 3, 7}, assigned={1: (1, 20.0 - MODEL.expected_place_s)})
    return s, g, p


def test_fig4_classification_one_safe_one_risky():
    s, g, p = fig4()
    assert p.done_belief(1) == pytest.approx(20.0)
    assert p.safe_set() == {4}
    assert p.near_set() == {6}
    far = Ned(-30.0, 1.2, -2.0)  # this robot cannot be ready to place before 20 s
    assert MODEL.until_place_s(s, s.brick(6), far) > 20.0
    assert p.risky_set(2, far, 0.0) == {6}
    near = s.stock  # from the stock it would be ready before brick 1 is on the wall
    assert MODEL.until_place_s(s, s.brick(6), near) < 20.0
    assert p.risky_set(2, near, 0.0) == set()


def test_safe_is_preferred_then_risky_then_wait():
    s, g, p = fig4()
    far = Ned(-30.0, 1.2, -2.0)
    t = p.handle(TaskRequest(uav=2, position=far), 0.0)
    assert t == Task(brick=4, risky=False, expected_done_s=pytest.approx(p.done_belief(4)))
    t = p.handle(TaskRequest(uav=3, position=far), 0.0)
    assert isinstance(t, Task) and t.brick == 6 and t.risky
    # brick 6's belief waits for brick 1 (20 s) then one place
    assert t.expected_done_s >= 20.0 + MODEL.expected_place_s - 1e-9
    assert isinstance(p.handle(TaskRequest(uav=4, position=far), 0.0), Wait)


def test_no_risky_mode_only_allocates_safe():
    s = wall([(0, 0.0, [G, G, G, G]), (1, 0.0, [R, G, G, G, R])])
    p = CentralizedPlanner(AssemblyGraph(s), MODEL, risky=False)
    p.resume(closed={2, 3, 7}, assigned={1: (1, 1.0)})
    assert p.handle(TaskRequest(uav=2, position=Ned(-90, 0, -2)), 0.0).brick == 4
    assert isinstance(p.handle(TaskRequest(uav=3, position=Ned(-90, 0, -2)), 0.0), Wait)


def test_place_check_hold_go_closed_and_completion():
    s, g, p = fig4()
    far = Ned(-30.0, 1.2, -2.0)
    p.handle(TaskRequest(uav=2, position=far), 0.0)  # 4
    p.handle(TaskRequest(uav=3, position=far), 0.0)  # 6 (risky)
    assert isinstance(p.handle(PlaceCheck(uav=3, brick=6), 15.0), Hold)
    assert p.handle(Placed(uav=1, brick=1), 18.0) == Ack()
    assert p.handle(PlaceCheck(uav=3, brick=6), 19.0) == Go()
    p.handle(Placed(uav=3, brick=6), 23.0)
    assert p.handle(PlaceCheck(uav=9, brick=6), 24.0) == Closed()
    # a UAV that found the slot filled (its brick fell) reports it: counted as a drop
    assert p.handle(Placed(uav=2, brick=6), 25.0) == Ack() and p.stats.dropped == 1


def test_go_home_when_complete():
    s = wall([(0, 0.0, [G])])
    p = CentralizedPlanner(AssemblyGraph(s), MODEL)
    t = p.handle(TaskRequest(uav=1, position=s.stock), 0.0)
    p.handle(Placed(uav=1, brick=t.brick), 10.0)
    assert p.complete
    assert p.handle(TaskRequest(uav=1, position=s.stock), 11.0) == GoHome()


def test_overrun_presumes_failure_and_reallocates():
    s = icuas2020()
    p = CentralizedPlanner(AssemblyGraph(s), MODEL, fault_margin_s=30.0)
    t = p.handle(TaskRequest(uav=1, position=s.stock), 0.0)
    deadline = p.next_deadline()
    assert deadline == pytest.approx(t.expected_done_s + 30.0)
    assert p.check(deadline - 0.1) == []
    [r] = p.check(deadline)
    assert (r.brick, r.uav, r.reason) == (t.brick, 1, "overrun")
    assert 1 in p.failed and t.brick in p.open
    # another robot gets the re-opened brick, places it; the late one is told Closed
    t2 = p.handle(TaskRequest(uav=2, position=s.stock), deadline)
    assert t2.brick == t.brick
    p.handle(Placed(uav=2, brick=t2.brick), deadline + 20)
    assert p.handle(PlaceCheck(uav=1, brick=t.brick), deadline + 21) == Closed()
    assert 1 not in p.failed  # it spoke again
    p.handle(Dropped(uav=1, brick=t.brick), deadline + 21)
    assert p.stats.dropped == 1 and p.stats.reallocations == 1


def test_late_robot_may_still_place_an_unplaced_reallocated_brick():
    s = icuas2020()
    p = CentralizedPlanner(AssemblyGraph(s), MODEL, fault_margin_s=5.0)
    t = p.handle(TaskRequest(uav=1, position=s.stock), 0.0)
    p.check(p.next_deadline())
    t2 = p.handle(TaskRequest(uav=2, position=s.stock), 100.0)
    assert t2.brick == t.brick
    assert p.handle(PlaceCheck(uav=1, brick=t.brick), 101.0) == Go()
    p.handle(Placed(uav=1, brick=t.brick), 105.0)
    assert t.brick in p.closed and t.brick not in p.assigned
    assert p.handle(PlaceCheck(uav=2, brick=t.brick), 110.0) == Closed()


def test_lost_robot_task_is_reallocated_at_once():
    s = icuas2020()
    p = CentralizedPlanner(AssemblyGraph(s), MODEL)
    t = p.handle(TaskRequest(uav=3, position=s.stock), 0.0)
    p.handle(Lost(uav=3), 5.0)
    assert t.brick in p.open and p.stats.reallocation_log[-1].reason == "lost"
    # its link comes back: it rejoins and gets work again
    again = p.handle(TaskRequest(uav=3, position=s.stock), 60.0)
    assert isinstance(again, Task) and 3 not in p.lost and 3 not in p.failed


def test_heuristics_by_name():
    s = icuas2020()
    g = AssemblyGraph(s)
    with pytest.raises(UnknownHeuristicError, match="h0, h1, h2, h3"):
        CentralizedPlanner(g, MODEL, heuristic="h9")
    # h0 is seeded: the same seed gives the same choices
    picks = []
    for _ in range(2):
        p = CentralizedPlanner(g, MODEL, heuristic="h0", seed=42)
        picks.append([p.handle(TaskRequest(uav=u, position=s.stock), 0.0) for u in (1, 2)])
    assert picks[0] == picks[1]


def test_resume_rejects_inconsistent_state():
    s = wall([(0, 0.0, [G, G, G, G])])
    p = CentralizedPlanner(AssemblyGraph(s), MODEL)
    with pytest.raises(PlannerError, match="depends on open"):
        p.resume(closed={4})


def test_h4_prefers_the_longest_chain_of_waiting_bricks():
    from skymason.planner.heuristics import make_heuristic

    s = icuas2020()
    g = AssemblyGraph(s)
    h4 = make_heuristic("h4", s, graph=g)
    level = {}
    for b in reversed(g.topological_order()):
        level[b] = 1 + max((level[d] for d in g.dependents[b]), default=0)
    for a in g.deps:
        for b in g.deps:
            if level[a] > level[b]:
                assert h4.score[a] < h4.score[b]
    # and it drives a complete mission
    from skymason.mission.config import MissionConfig
    from skymason.mission.runner import simulate

    assert simulate(MissionConfig(heuristic="h4")).complete


def test_holder_of_a_risky_brick_abandons_it_when_its_dependency_is_orphaned():
    from skymason.planner.messages import Abandon

    s, g, p = fig4()
    far = Ned(-30.0, 1.2, -2.0)
    p.handle(TaskRequest(uav=2, position=far), 0.0)  # brick 4 (safe)
    t = p.handle(TaskRequest(uav=3, position=far), 0.0)  # brick 6 (risky, waits on brick 1 of UAV 1)
    assert t.brick == 6 and t.risky
    p.handle(Lost(uav=1), 5.0)  # brick 1 is re-opened; nobody takes it (UAVs 2 and 3 are busy)
    assert isinstance(p.handle(PlaceCheck(uav=3, brick=6), 20.0), Hold)
    assert isinstance(p.handle(PlaceCheck(uav=3, brick=6), 29.0), Hold)
    assert p.handle(PlaceCheck(uav=3, brick=6), 30.0) == Abandon()
    assert 6 in p.open and 1 in p.open


def test_two_uavs_one_crashing_never_deadlocks():
    from skymason.mission.config import CrashSpec, MissionConfig
    from skymason.mission.runner import simulate

    for seed in range(3):
        for crash_at in range(20, 300, 20):
            r = simulate(MissionConfig(uavs=2, seed=seed, crashes=(CrashSpec(2, crash_at + 0.2),)))
            assert r.complete, (seed, crash_at, r.end_reason)

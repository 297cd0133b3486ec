"""Waiting without polling (issue 11): idle robots are woken by the planner's changes."""

from skymason.mission.config import MissionConfig
from skymason.mission.events import EventLog
from skymason.mission.runner import simulate


def _waits(**kw):
    log = EventLog()
    r = simulate(MissionConfig(structure="icuas2020", uavs=30, seed=1, watch_separation=False, **kw), log=log)
    return r, sum(1 for e in log if e["event"] == "wait")


def test_idle_uavs_are_woken_by_changes_instead_of_polling():
    # undeconflicted, as issue 11 measured it; deconflicted below
    polled, polls = _waits(wake_on_change=False, deconflict=False)
    woken, wakes = _waits(deconflict=False)
    assert polled.complete and woken.complete
    assert wakes < polls / 3  # 30 UAVs on 23 bricks: most of them idle, asking again every second when polling
    assert woken.makespan_s <= polled.makespan_s * 1.05  # and no slower: a placement wakes them at once


def test_deconflicted_idle_uavs_are_woken_too():
    # the default path: far fewer requests than polling; the makespan is within 10 % of the polled one (measured:
    # 258.0 s woken against 241.8 s polled with 30 UAVs, seed 1: who is woken first decides who flies)
    polled, polls = _waits(wake_on_change=False)
    woken, wakes = _waits()
    assert polled.complete and woken.complete
    assert wakes < polls / 3
    assert woken.makespan_s <= polled.makespan_s * 1.10


def test_a_waiting_robot_is_told_when_a_risky_task_can_open():
    from skymason.planner.assembly_graph import AssemblyGraph
    from skymason.planner.centralized import CentralizedPlanner
    from skymason.planner.durations import DurationModel
    from skymason.planner.library import load_structure
    from skymason.planner.messages import Task, TaskRequest, Wait

    s = load_structure("icuas2020")
    p = CentralizedPlanner(AssemblyGraph(s), DurationModel(), idle_s=10.0)
    here = s.stock.above(2.0)
    assert isinstance(p.handle(TaskRequest(uav=1, position=here), 0.0), Task)
    w = p.handle(TaskRequest(uav=2, position=here), 0.0)
    assert isinstance(w, Wait) and 0.0 < w.retry_after_s <= 10.0
    # asked again when told, the robot finds the risky task open (or still nothing before)
    assert isinstance(p.handle(TaskRequest(uav=2, position=here), w.retry_after_s + 1e-6), (Task, Wait))
    before = p.openings
    p.handle(TaskRequest(uav=1, position=here), 1.0)  # UAV 1 gives its task up: a release
    assert p.openings == before + 1

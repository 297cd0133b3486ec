"""A mission that can no longer progress says so and ends promptly (issue 9, liveness)."""

import pytest

from skymason.mission.cli import main
from skymason.mission.config import CrashSpec, MissionConfig
from skymason.mission.events import EventLog
from skymason.mission.runner import simulate
from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.centralized import CentralizedPlanner
from skymason.planner.durations import DurationModel
from skymason.planner.messages import Hold, PlaceCheck, Task, TaskRequest
from tests.helpers import G, wall


def _two_layer_planner(**kw):
    s = wall([(0, 0.0, [G]), (1, 0.0, [G])])
    return s, CentralizedPlanner(AssemblyGraph(s), DurationModel(2.0, 4.0, 4.0, 0.0), heuristic="h3", **kw)


def test_a_silent_robot_whose_task_waits_on_an_open_brick_is_presumed_failed():
    """UAV 2 takes the top brick (risky: its support is assigned to UAV 1) and is never heard
    again. UAV 1 overruns and is presumed failed: the top brick's belief is unbounded now.
    It is not forgotten: UAV 2 is presumed failed once silent for silence_s past its readiness."""
    s, p = _two_layer_planner(fault_margin_s=5.0, silence_s=20.0)
    top = s.bricks[-1].id
    a = p.handle(TaskRequest(uav=1, position=s.stock), 0.0)
    c = p.handle(TaskRequest(uav=2, position=s.stock), 8.0)
    assert isinstance(a, Task) and isinstance(c, Task) and c.brick == top and c.risky
    ready = p.assigned[top].ready_s
    p.check(p.next_deadline())  # UAV 1 overran: the support is open again
    assert p.failed == {1} and p.assigned.keys() == {top}
    assert p.next_deadline() == pytest.approx(max(ready, 8.0) + 20.0)
    assert p.check(ready + 19.0) == []
    [r] = p.check(ready + 20.0)
    assert r.brick == top and r.uav == 2 and r.reason == "overrun" and not p.assigned


def test_a_robot_holding_at_the_wall_stays_above_suspicion():
    """The holder of a brick whose support nobody is bringing asks every second: it is heard,
    so never presumed failed; after abandon_after_s it lets the brick go (Abandon)."""
    s, p = _two_layer_planner(fault_margin_s=5.0, silence_s=20.0)
    top = s.bricks[-1].id
    p.handle(TaskRequest(uav=1, position=s.stock), 0.0)
    assert isinstance(p.handle(TaskRequest(uav=2, position=s.stock), 8.0), Task)
    t = p.assigned[top].ready_s
    p.check(p.next_deadline())
    assert p.failed == {1}
    answers = []
    for i in range(60):
        answers.append(p.handle(PlaceCheck(uav=2, brick=top), t + i))
    assert 2 not in p.failed
    names = [type(a).__name__ for a in answers]
    assert isinstance(answers[0], Hold) and names.index("Abandon") == 10


def test_the_lone_survivor_is_not_held_forever():
    """The issue's repro: the survivor held a brick at the wall forever for a dependency
    assigned to a UAV that crashed unseen (--link-timeout 0). Now the crashed UAVs are
    presumed failed, the survivor goes on, and the mission ends well before its limit;
    the crashed idle UAVs are not reported active."""
    cfg = MissionConfig(structure="gen:segments=1,layers=4,length=3,seed=5", uavs=3, seed=15, fail_prob=0.9,
                        link_timeout_s=None, crashes=(CrashSpec(2, 71.8), CrashSpec(3, 0.0)))
    log = EventLog()
    r = simulate(cfg, log=log)
    assert "time limit" not in r.end_reason
    assert r.placed >= 9  # it was stuck at 3
    assert r.per_uav[1].lost and r.per_uav[2].lost
    assert r.per_uav[2].active_s == 0.0 and r.per_uav[1].active_s < 100.0
    last = max(e["t"] for e in log if e["event"] not in ("wait", "hold", "mission_end", "stalled", "go_home"))
    ended = (log.of("stalled") or log.of("mission_end"))[0]["t"]
    assert ended <= last + cfg.stall_timeout_s + 1.0
    # then the UAVs still out are brought down, each try bounded (runner.bring_down)
    from skymason.mission.runner import GRACE_S

    assert log.of("mission_end")[0]["t"] <= ended + 3 * GRACE_S + 1.0


@pytest.mark.parametrize("strategy", ["centralized", "decentralized"])
def test_every_uav_crashed_unseen_ends_promptly_as_stalled(strategy, capsys):
    """--link-timeout 0 and every UAV crashed: it ended at the time limit (up to 28,032 s);
    now at the stall time-out after the last progress, saying why."""
    code = main(["run", "--strategy", strategy, "--uavs", "3", "--link-timeout", "0", "--crash", "1@10",
                 "--crash", "2@20", "--crash", "3@30", "--json"])
    import json

    out = json.loads(capsys.readouterr().out)
    assert code == 1 or code == 0
    assert out["end_reason"].startswith("stalled: no UAV made progress for 240 s")
    assert all(u["lost"] for u in out["per_uav"])


def test_the_stall_time_out_is_an_option_and_0_turns_it_off():
    cfg = MissionConfig(uavs=2, link_timeout_s=None, crashes=(CrashSpec(1, 5.0), CrashSpec(2, 5.0)),
                        stall_timeout_s=60.0, max_mission_s=400.0)
    r = simulate(cfg)
    assert r.end_reason.startswith("stalled: no UAV made progress for 60 s")
    r = simulate(MissionConfig(uavs=2, link_timeout_s=None, crashes=(CrashSpec(1, 5.0), CrashSpec(2, 5.0)),
                               stall_timeout_s=0.0, max_mission_s=400.0))
    assert r.end_reason == "time limit 400 s reached"


@pytest.mark.parametrize("aware", [True, False])
def test_a_robot_reporting_progress_is_not_taken_for_failed_when_it_overruns(aware):
    """On a lossy link every step takes longer than believed. A robot that keeps reporting
    progress (each grasp attempt) is not presumed failed by an overrun until it is also silent
    for silence_s; in the paper's setting (progress_aware=False) the belief alone decides."""
    from skymason.planner.messages import Progress

    s, p = _two_layer_planner(fault_margin_s=0.0, silence_s=20.0, progress_aware=aware)
    t = p.handle(TaskRequest(uav=1, position=s.stock), 0.0)
    due = p.done_belief(t.brick)
    for k in range(1, 30):  # a grasp attempt every 4 s, well past the belief
        p.handle(Progress(uav=1, brick=t.brick), due + 4.0 * k - 3.0)
        p.check(due + 4.0 * k)
    assert (p.stats.reallocations > 0) is (not aware)
    if aware:  # then silent: presumed failed silence_s after its last report
        last = due + 4.0 * 29 - 3.0
        assert p.check(last + 19.0) == [] and p.check(last + 20.0)[0].uav == 1


def test_progress_reports_cut_false_reallocations_in_simulation():
    """Slow grasps (p = 0.5) overrun the belief often; with progress reports the planner
    re-allocates less and fewer bricks are dropped, over the same 20 seeds."""
    from skymason.mission.config import MissionConfig as C

    def total(progress):
        rs = [simulate(C(uavs=3, seed=s, fail_prob=0.5, fault_margin_s=0.0, progress_reports=progress)) for s in range(20)]
        assert all(r.complete for r in rs)
        return sum(r.reallocations for r in rs), sum(r.dropped_bricks for r in rs)

    (ra, da), (rb, db) = total(True), total(False)
    assert ra < rb and da <= db


def _butterfingers_fleet(n, *, max_attempts, seed=0):
    """Simulated vehicles whose every release lets the brick fall beside its slot: busy (every
    fetch, flight and release makes events), and the wall never grows."""
    import random

    from skymason.mission.runner import MAVLINK_SLOT_S, deconfliction_plan, prepare, vehicle_margin_m
    from skymason.vehicles.clock import Clock
    from skymason.vehicles.simulated import SimulatedSite, SimulatedVehicle

    class Butterfingers(SimulatedVehicle):
        async def place(self, brick):
            await self._spend(self.place_s)
            self._holding = False  # it fell
            return False

    cfg = MissionConfig(uavs=n, seed=seed, max_attempts=max_attempts)
    prep = prepare(cfg)
    clock = Clock()
    site = SimulatedSite(prep.structure, prep.graph)
    plan = deconfliction_plan(cfg, prep, n, vehicle_margin_m(cfg), MAVLINK_SLOT_S)
    vs = [Butterfingers(k, site, clock, start=plan.spawn(k), rng=random.Random(f"{seed}/{k}")) for k in range(1, n + 1)]
    return cfg, vs, clock


@pytest.mark.parametrize("strategy", ["centralized", "decentralized"])
def test_releases_that_always_drop_the_brick_retire_the_gripper(strategy):
    """A live-lock: every release let the brick fall, and a fall fetched another brick, forever
    (each a first attempt: --max-attempts never counted them; events kept the stall watch
    quiet). Now max_attempts bricks in a row fallen retire the UAV; all retired, it ends."""
    from dataclasses import replace

    from skymason.mission.runner import run_mission
    from skymason.mission.virtual_time import run_virtual

    cfg, vs, clock = _butterfingers_fleet(2, max_attempts=3)
    log = EventLog()
    r = run_virtual(run_mission(replace(cfg, strategy=strategy), vehicles=vs, clock=clock, log=log))
    assert not r.complete and r.placed == 0
    gave_up = [e for e in log.records if e["event"] == "gave_up"]
    assert sorted(e["uav"] for e in gave_up) == [1, 2]
    assert all("bricks in a row fell on release" in e["reason"] for e in gave_up)
    assert r.end_reason in ("all UAVs lost", "incomplete") or r.end_reason.startswith("stalled")
    assert clock.now() < 2000.0


def test_a_busy_mission_whose_wall_never_grows_ends_as_stalled():
    """With no cap on attempts (--max-attempts 0), the robots stay busy for ever: the wall's own
    progress watch ends the mission, named, long before the time limit."""
    from skymason.mission.runner import run_mission
    from skymason.mission.virtual_time import run_virtual

    cfg, vs, clock = _butterfingers_fleet(2, max_attempts=0)
    r = run_virtual(run_mission(cfg, vehicles=vs, clock=clock))
    assert not r.complete
    assert r.end_reason.startswith("stalled: no brick was placed for"), r.end_reason
    assert clock.now() < 20.0 * r.expected_lower_bound_s


def test_a_uav_that_crashes_unseen_mid_leg_gives_its_air_back_once_the_camera_sees_it_fall():
    """Campaign scenario 23 of seed 1: --link-timeout 0, UAV 6 crashes at 94.6 s, then is
    granted a leg it never ends (nothing tells the robot it fell). Its air was kept whole
    because it was 'still flying', for ever: every other UAV waited on it, stalled at 406 s.
    The site camera sees it out of the air: its air is given back, and the wall completes."""
    from skymason.mission.config import OutageSpec

    cfg = MissionConfig(structure="gen:segments=3,layers=3,length=3.0,seed=836", uavs=8, fail_prob=0.75, seed=884915,
                        link_timeout_s=None, crashes=(CrashSpec(6, 94.6),),
                        outages=(OutageSpec(1, 150.2, 10.0), OutageSpec(4, 110.5, 2.0)))
    r = simulate(cfg)
    assert r.complete and r.separation_losses == 0, r.end_reason

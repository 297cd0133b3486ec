"""Issue 19: deconfliction is the default path, and it plans the air with the bricks.

What a user gets without flags keeps every UAV's protected volume apart (simulated here; the
MAVLink backends in their own tests); a deconflicted mission that can no longer progress ends
``stalled``; idle UAVs never storm the planner; the airspace kernel grants in ticket order
and lets a way out be granted over a UAV that is already leaving.
"""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from skymason.mission.cli import main
from skymason.mission.config import CrashSpec, MissionConfig, OutageSpec
from skymason.mission.events import EventLog
from skymason.mission.runner import simulate
from skymason.planner.airspace import AirspacePlan, AirspaceReservations
from skymason.planner.geometry import Ned
from skymason.planner.library import icuas2020
from skymason.planner.separation import Separation


def test_a_mission_is_deconflicted_unless_the_user_says_otherwise():
    assert MissionConfig().deconflict is True
    from skymason.mission.config import preset

    assert preset("paper")["deconflict"] is False  # the paper's experiments ignore collisions


@pytest.mark.parametrize("structure", ["icuas2020", "mbzirc2020"])
@pytest.mark.parametrize("uavs", [3, 5, 10])
@pytest.mark.parametrize("strategy", ["centralized", "decentralized"])
def test_the_default_run_keeps_every_uav_apart(structure, uavs, strategy):
    r = simulate(MissionConfig(structure=structure, uavs=uavs, strategy=strategy))
    assert r.complete, r.end_reason
    assert r.separation_losses == 0
    assert r.min_separation_m is not None and r.min_separation_m >= Separation().horizontal_m - 1e-6


def test_the_first_command_shows_no_separation_loss(capsys):
    assert main(["run"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[2].split()[:3] == ["separation", "losses", "0"], out[:4]  # on the summary's first lines
    assert main(["run", "--no-deconflict"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "not deconflicted" in lines[2] and int(lines[2].split()[2]) > 0


def test_the_paper_preset_flies_undeconflicted_and_says_so(capsys):
    assert main(["run", "--preset", "paper", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["deconflicted"] is False and s["separation_losses"] > 0


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    segments=st.integers(1, 3), layers=st.integers(1, 3), length=st.sampled_from([1.8, 2.4, 3.0, 4.2]),
    wall_seed=st.integers(0, 999), uavs=st.integers(2, 10), p=st.sampled_from([0.0, 0.25, 0.5]),
    strategy=st.sampled_from(["centralized", "decentralized"]), seed=st.integers(0, 10**6),
    crash=st.one_of(st.none(), st.tuples(st.integers(1, 10), st.floats(0.0, 200.0))),
    outage=st.one_of(st.none(), st.tuples(st.integers(1, 10), st.floats(0.0, 200.0), st.sampled_from([5.0, 60.0]))),
)
def test_default_missions_never_lose_separation(segments, layers, length, wall_seed, uavs, p, strategy, seed, crash,
                                                outage):
    crashes = (CrashSpec(min(crash[0], uavs), round(crash[1], 1)),) if crash else ()
    outages = (OutageSpec(min(outage[0], uavs), round(outage[1], 1), outage[2]),) \
        if outage and not (crash and min(crash[0], uavs) == min(outage[0], uavs)) else ()
    cfg = MissionConfig(structure=f"gen:segments={segments},layers={layers},length={length},seed={wall_seed}",
                        uavs=uavs, fail_prob=p, strategy=strategy, seed=seed, crashes=crashes, outages=outages)
    r = simulate(cfg)
    assert r.separation_losses == 0, (cfg, r.min_separation_m)
    assert r.complete or all(u.lost for u in r.per_uav) or r.end_reason.startswith("stalled"), r.end_reason
    assert r.extra["premature_placements"] == 0


@pytest.mark.parametrize("strategy", ["centralized", "decentralized"])
@pytest.mark.parametrize("uavs", [3, 10])
def test_a_deconflicted_mission_nobody_can_finish_ends_stalled_within_the_stall_time_out(strategy, uavs):
    # every UAV stops at 40 s and no link says so (--link-timeout 0): nothing can progress
    log = EventLog()
    cfg = MissionConfig(uavs=uavs, strategy=strategy, link_timeout_s=None, stall_timeout_s=60.0,
                        crashes=tuple(CrashSpec(u, 40.0) for u in range(1, uavs + 1)))
    r = simulate(cfg, log=log)
    assert r.end_reason.startswith("stalled"), r.end_reason
    from skymason.mission.runner import QUIET_EVENTS

    end = next(rec["t"] for rec in log.records if rec["event"] == "stalled")
    last = max(rec["t"] for rec in log.records if rec["event"] not in QUIET_EVENTS | {"stalled"})
    assert end - last <= 60.0 + 1e-6, (last, end)  # the stall time-out after the last sign of progress
    assert end <= 40.0 + 300.0, end  # that last sign is the planner presuming the last silent UAV failed


def test_idle_uavs_never_storm_the_planner():
    # issue 19: with 4 UAVs and --deconflict, idle UAVs logged 2,500-5,000 waits per mission second
    log = EventLog()
    r = simulate(MissionConfig(uavs=4, fail_prob=0.0), log=log)
    assert r.complete
    waits = sum(rec["event"] == "wait" for rec in log.records)
    assert waits <= 2.0 * r.makespan_s, waits  # at most a couple a second across the fleet


def test_requests_queue_in_ticket_order_and_never_wait_for_a_younger_one():
    r = AirspaceReservations(Separation())
    r.request(1, [Ned(0, 0, -3), Ned(0, 20, -3)])  # UAV 1 holds a line east
    across = [Ned(-10, 10, -3), Ned(10, 10, -3)]
    assert not r.request(2, across, ticket=1.0)  # refused: it queues
    assert not r.request(3, [Ned(-10, 11, -3), Ned(10, 11, -3)], ticket=2.0)
    r.release(1)
    assert not r.request(3, [Ned(-10, 11, -3), Ned(10, 11, -3)], ticket=2.0)  # UAV 2 asked first, for the same air
    assert r.request(2, across, ticket=1.0)
    assert r.waiting() == {3: 2.0}
    assert r.request(4, [Ned(50, 50, -3)], ticket=3.0)  # air nobody waits for is granted at once


def test_every_giving_back_of_air_is_announced():
    r = AirspaceReservations(Separation())
    heard: list[int] = []
    r.listeners.append(lambda: heard.append(r.version))
    r.request(1, [Ned(0, 0, -3), Ned(0, 20, -3)])
    r.progress(1, [Ned(0, 10, -3), Ned(0, 20, -3)])
    r.release(1)
    assert heard == [1, 2]


def test_a_way_out_may_be_granted_over_a_uav_leaving_but_is_flown_only_once_it_is_gone():
    r = AirspaceReservations(Separation())
    out1 = [Ned(0, 0, -1), Ned(-4, 0, -1), Ned(-4, 0, -4)]
    assert r.request(1, out1)
    assert r.leave(1, out1)  # UAV 1 leaves the slot at (0, 0)
    visit = [Ned(0, 1, -4), Ned(0, 1, -1), Ned(0, 1, 0), Ned(0, 1, -1), Ned(-4, 1.5, -1), Ned(-4, 4, -4)]
    assert not r.request(2, visit)  # the way down is in UAV 1's air
    r.progress(1, [Ned(-4, 0, -2.5), Ned(-4, 0, -4)])  # climbing at its holding point
    assert not r.request(2, visit)  # the whole visit, way out included, still meets it
    assert r.request(2, visit, way_out=3)  # the way out is flown later, once UAV 1 is gone
    assert not r.leave(2, visit[3:])  # not yet
    r.progress(1, [Ned(-4, 0, -4)])
    r.release(1)
    assert r.leave(2, visit[3:])


def test_holding_points_wait_near_the_wall_clear_of_every_slot_and_above_every_pad():
    s = icuas2020()
    for n, margin in ((3, 0.05), (10, 0.05), (3, 1.0), (10, 1.0)):
        plan = AirspacePlan(s, n, Separation(), margin_m=margin)
        gap = Separation().horizontal_m + margin
        for h in plan.holds:
            assert min(h.horizontal_distance_to(b.pose.position) for b in s.bricks) >= gap
            assert min(b.pose.position.north_m for b in s.bricks) - h.north_m < 2 * plan.gap_m  # near the wall
            assert plan.pads[0].down_m - 2.0 - h.down_m >= Separation().height_m + margin
        assert all(a.horizontal_distance_to(b) >= gap for i, a in enumerate(plan.holds) for b in plan.holds[i + 1:])
        # the middle pads to the lowest numbers: a small fleet works close to the wall
        assert plan.pads[0].horizontal_distance_to(s.stock) == pytest.approx(
            min(p.horizontal_distance_to(s.stock) for p in plan.pads))


def test_the_planner_gives_a_zone_to_one_uav_at_a_time_and_prefers_the_one_that_frees_soonest():
    from skymason.mission.prepared import prepare
    from skymason.planner.centralized import CentralizedPlanner
    from skymason.planner.messages import Task, TaskRequest

    prep = prepare(MissionConfig(structure="mbzirc2020", fail_prob=0.0))
    planner = CentralizedPlanner(prep.graph, prep.model, heuristic="h4", spacing_m=3.0, queue_depth=0)
    at = Ned(-8.0, 7.0, -2.0)
    tasks = [planner.handle(TaskRequest(uav=k, position=at), 0.0) for k in (1, 2, 3)]
    bricks = [t.brick for t in tasks if isinstance(t, Task)]
    assert len(bricks) >= 2
    pos = [prep.structure.brick(b).pose.position for b in bricks]
    assert all(a.horizontal_distance_to(b) >= 3.0 for i, a in enumerate(pos) for b in pos[i + 1:])
    assert math.isfinite(planner.done_belief(bricks[0]))

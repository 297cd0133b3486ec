import asyncio
import json
import time
from collections import Counter

import pytest
from hypothesis import given, settings, strategies as st

from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.library import load_structure
from skymason.mission.config import ConfigError, CrashSpec, MissionConfig, OutageSpec
from skymason.mission.events import EventLog
from skymason.mission.runner import simulate
from skymason.mission.virtual_time import VirtualDeadlock, VirtualTimeLoop, run_virtual


def placements(log: EventLog) -> list[int]:
    return [r["brick"] for r in log if r["event"] == "place_ok"]


def check_order(structure: str, order: list[int]) -> None:
    g = AssemblyGraph(load_structure(structure))
    assert Counter(order) == Counter(list(g.deps)), "every brick placed exactly once"
    assert g.is_order_valid(order), "no brick placed before its dependencies"


def test_default_mission_places_every_brick_once_in_order():
    log = EventLog()
    r = simulate(MissionConfig(), log=log)
    assert r.complete and r.placed == r.bricks == 23
    check_order("icuas2020", placements(log))
    assert r.extra["premature_placements"] == 0
    assert r.lower_bound_s <= r.makespan_s
    assert 0.0 < r.active_ratio <= 1.0
    assert {e["event"] for e in log} >= {"mission_start", "assigned", "pick_ok", "place_ok", "go_home", "done"}


def test_event_log_is_json_lines_with_required_fields(tmp_path):
    f = tmp_path / "events.jsonl"
    with f.open("w") as s:
        simulate(MissionConfig(seed=3), events=s)
    lines = f.read_text().splitlines()
    assert lines
    for line in lines:
        rec = json.loads(line)
        assert {"t", "uav", "event", "brick"} <= set(rec)
    ts = [json.loads(l)["t"] for l in lines]
    assert ts == sorted(ts)
    uavs = {json.loads(l)["uav"] for l in lines} - {None}
    assert uavs == {1, 2, 3}


def test_same_seed_same_event_log():
    a, b, c = EventLog(), EventLog(), EventLog()
    simulate(MissionConfig(seed=11, heuristic="h0"), log=a)
    simulate(MissionConfig(seed=11, heuristic="h0"), log=b)
    simulate(MissionConfig(seed=12, heuristic="h0"), log=c)
    assert a.to_jsonl() == b.to_jsonl()
    assert a.to_jsonl() != c.to_jsonl()


@pytest.mark.parametrize("crash_at", [5.0, 40.0, 60.0, 120.0])
def test_one_of_three_crashing_the_others_finish(crash_at):
    log = EventLog()
    r = simulate(MissionConfig(crashes=(CrashSpec(2, crash_at),), seed=1), log=log)
    assert r.complete
    check_order("icuas2020", placements(log))
    assert [e["uav"] for e in log.of("lost")] == [2]
    assert r.per_uav[1].lost and not r.per_uav[0].lost and not r.per_uav[2].lost
    assert all(e["uav"] != 2 or e["t"] <= crash_at for e in log.of("place_ok"))


def test_crash_holding_a_task_is_reallocated():
    log = EventLog()
    r = simulate(MissionConfig(crashes=(CrashSpec(1, 10.0),), seed=0), log=log)
    assert r.complete and r.reallocations >= 1
    assert log.of("reallocated")[0]["uav"] == 1


def test_long_outage_is_noticed_by_the_link_then_the_uav_rejoins():
    log = EventLog()
    r = simulate(MissionConfig(outages=(OutageSpec(1, 8.0, 80.0),), seed=2), log=log)
    assert r.complete
    check_order("icuas2020", placements(log))
    [lost] = [e for e in log.of("lost") if e["uav"] == 1]
    assert lost["t"] == pytest.approx(8.0 + 3.0)  # silent for the link timeout
    re = log.of("reallocated")
    assert re and re[0]["uav"] == 1 and re[0]["reason"] == "lost"
    [back] = [e for e in log.of("rejoined") if e["uav"] == 1]
    assert back["t"] >= 88.0 and not r.per_uav[0].lost
    assert any(e["uav"] == 1 and e["t"] > 88.0 for e in log.of("place_ok") + log.of("dropped"))


def test_without_link_detection_the_planner_notices_by_overrun_as_in_the_paper():
    log = EventLog()
    r = simulate(MissionConfig(outages=(OutageSpec(1, 8.0, 80.0),), seed=2, fault_margin_s=20.0, link_timeout_s=None),
                 log=log)
    assert r.complete and not log.of("lost")
    re = log.of("reallocated")
    assert re and re[0]["uav"] == 1 and re[0]["reason"] == "overrun"
    # UAV 1 comes back and works again after its outage
    assert any(e["uav"] == 1 and e["t"] > 88.0 for e in log.of("place_ok") + log.of("dropped"))


def test_a_crash_while_idle_is_noticed_before_the_next_task():
    log = EventLog()
    r = simulate(MissionConfig(crashes=(CrashSpec(3, 2.0),), seed=0), log=log)
    assert r.complete
    [c] = log.of("lost")
    assert c["uav"] == 3 and c["t"] == pytest.approx(5.0)
    assert not [e for e in log.of("assigned") if e["uav"] == 3 and e["t"] > 2.0 + 3.0]


def test_paper_mode_crash_is_detected_by_overrun():
    r = simulate(MissionConfig(crashes=(CrashSpec(2, 40.0),), seed=1, link_timeout_s=None))
    assert r.complete and r.reallocations >= 1


def test_dropped_brick_when_late_uav_finds_its_slot_filled():
    # a short margin makes the planner re-allocate UAV 1's brick during its outage; whoever
    # arrives second finds the slot filled and drops its brick
    drops = 0
    for seed in range(10):
        r = simulate(MissionConfig(outages=(OutageSpec(1, 12.0, 25.0),), seed=seed, fault_margin_s=3.0))
        assert r.complete
        drops += r.dropped_bricks
    assert drops >= 1


def test_all_uavs_lost_ends_incomplete():
    r = simulate(MissionConfig(uavs=2, crashes=(CrashSpec(1, 30.0), CrashSpec(2, 31.0))))
    assert not r.complete and r.makespan_s is None and r.end_reason == "all UAVs lost"


def test_bad_config_is_rejected():
    with pytest.raises(ConfigError, match="1..3"):
        simulate(MissionConfig(crashes=(CrashSpec(4, 1.0),)))
    with pytest.raises(ConfigError):
        simulate(MissionConfig(fail_prob=1.0))


def test_virtual_time_is_fast():
    t = time.perf_counter()
    r = simulate(MissionConfig())
    assert r.makespan_s > 100.0  # a ~3 minute mission...
    assert time.perf_counter() - t < 10.0  # ...in (much) less than real time, even on a loaded machine


def test_virtual_loop_detects_deadlock():
    async def stuck():
        await asyncio.Event().wait()

    with pytest.raises(VirtualDeadlock):
        run_virtual(stuck())


def test_missions_can_share_one_loop():
    loop = VirtualTimeLoop()
    try:
        a = simulate(MissionConfig(seed=5), loop=loop)
        b = simulate(MissionConfig(seed=5), loop=loop)
    finally:
        loop.close()
    assert a.summary() == b.summary()


@settings(max_examples=25, deadline=None)
@given(segments=st.integers(1, 3), layers=st.integers(1, 4), seed=st.integers(0, 1000), uavs=st.integers(1, 5),
       heuristic=st.sampled_from(["h0", "h1", "h2", "h3"]), risky=st.booleans())
def test_property_missions_on_generated_walls(segments, layers, seed, uavs, heuristic, risky):
    spec = f"gen:segments={segments},layers={layers},length=3.0,seed={seed}"
    log = EventLog()
    r = simulate(MissionConfig(structure=spec, uavs=uavs, heuristic=heuristic, risky=risky, seed=seed), log=log)
    assert r.complete
    check_order(spec, placements(log))
    assert r.extra["premature_placements"] == 0


def test_mbzirc_wall_with_more_uavs():
    log = EventLog()
    r = simulate(MissionConfig(structure="mbzirc2020", uavs=6), log=log)
    assert r.complete
    check_order("mbzirc2020", placements(log))


def test_a_brick_that_falls_on_a_filled_slot_is_found_placed():
    from skymason.planner.geometry import Ned
    from skymason.mission.metrics import UavStats
    from skymason.mission.pick_and_place import Delivery, GateAnswer, deliver
    from skymason.vehicles.base import Health
    from skymason.vehicles.clock import Clock

    class FellVehicle:
        uav_id = 1

        async def place(self, brick):
            return False  # DENIED: the slot is filled, the brick fell

        async def health(self):
            return Health(1, True, True, Ned(0, 0, 0), 0.0, None, holding_brick=False)

        async def observe_site(self):
            return frozenset({7})

    async def gate():
        return GateAnswer.GO, 0.0

    s = load_structure("icuas2020")
    log, stats = EventLog(), UavStats(1)
    out = run_virtual(deliver(FellVehicle(), s.brick(7), gate, Clock(), log, stats))
    assert out is Delivery.FOUND_PLACED and stats.dropped == 1
    assert [e["event"] for e in log] == ["releasing", "place_fail", "dropped", "found_placed"]


def _fleet_with_grippers(fail_probs, seed=0):
    """Simulated vehicles with their own gripper failure probabilities (1.0: broken)."""
    import random

    from skymason.mission.runner import MAVLINK_SLOT_S, deconfliction_plan, prepare, vehicle_margin_m
    from skymason.vehicles.clock import Clock
    from skymason.vehicles.simulated import SimulatedSite, SimulatedVehicle

    cfg = MissionConfig(uavs=len(fail_probs), seed=seed, max_attempts=6)
    prep = prepare(cfg)
    clock = Clock()
    site = SimulatedSite(prep.structure, prep.graph)
    # the default mission (deconflicted): vehicles given to run_mission fly by the plan it makes
    # for given vehicles (their margin and slot), so each starts at that plan's spawn point
    plan = deconfliction_plan(cfg, prep, len(fail_probs), vehicle_margin_m(cfg), MAVLINK_SLOT_S)
    vs = [SimulatedVehicle(k, site, clock, start=plan.spawn(k),
                           rng=random.Random(f"{seed}/{k}"), fail_prob=p)
          for k, p in enumerate(fail_probs, start=1)]
    return cfg, vs, clock, site


@pytest.mark.parametrize("strategy", ["centralized", "decentralized"])
def test_a_broken_gripper_gives_up_and_its_task_goes_to_another_uav(strategy):
    from dataclasses import replace

    from skymason.mission.runner import run_mission

    cfg, vs, clock, site = _fleet_with_grippers([1.0, 0.0, 0.0])
    cfg = replace(cfg, strategy=strategy)
    log = EventLog()
    r = run_virtual(run_mission(cfg, vehicles=vs, clock=clock, log=log))
    assert r.complete and len(site.placed) == r.bricks
    [gave] = log.of("gave_up")
    assert gave["uav"] == 1 and "6 grasp attempts in a row failed" in gave["reason"]
    assert r.per_uav[0].lost and r.per_uav[0].pick_fails == 6
    if strategy == "centralized":
        assert [e["reason"] for e in log.of("reallocated") if e["uav"] == 1] == ["gave_up"]


def test_every_gripper_broken_ends_the_mission_with_a_clear_reason_not_a_loop():
    from skymason.mission.runner import run_mission

    cfg, vs, clock, site = _fleet_with_grippers([1.0, 1.0])
    log = EventLog()
    r = run_virtual(run_mission(cfg, vehicles=vs, clock=clock, log=log))
    assert not r.complete and r.end_reason == "all UAVs lost" and not site.placed
    assert sorted(e["uav"] for e in log.of("gave_up")) == [1, 2]
    assert sum(u.pick_fails for u in r.per_uav) == 12 and r.makespan_s is None

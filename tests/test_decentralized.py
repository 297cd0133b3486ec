"""The communication-less strategy: Algorithm 3 agents, observing robots, emergent re-allocation."""

import pytest
from hypothesis import given, settings, strategies as st

from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.decentralized import CommunicationlessAgent, Execute, Finished, Observe
from skymason.planner.errors import UnknownHeuristicError
from skymason.planner.library import load_structure
from skymason.mission.config import CrashSpec, MissionConfig
from skymason.mission.events import EventLog
from skymason.mission.runner import prepare, run_mission, simulate, simulated_fleet
from skymason.mission.virtual_time import VirtualTimeLoop
from skymason.vehicles.clock import Clock
from tests.helpers import G, wall

# layer 0: [G G G G] = 1..4 (2 central); layer 1: [G G G G] = 5..8 (6 central)
FIG9 = wall([(0, 0.0, [G, G, G, G]), (1, 0.0, [G, G, G, G])])
OWNER = {1: 1, 5: 1, 2: 2, 3: 2, 6: 2, 7: 2, 4: 3, 8: 3}


def agent(uav, **kw):
    return CommunicationlessAgent(uav, AssemblyGraph(FIG9), OWNER, **kw)


def test_fig9_estimate_and_classification():
    placed = {2}
    a1, a2, a3 = agent(1), agent(2), agent(3)
    assert a1.graph.topological_order() == [2, 1, 3, 4, 6, 5, 7, 8]
    # robot 1 hopes the others place everything of theirs that does not wait on its own bricks
    c1 = a1.classify(placed)
    assert c1.estimate == {2, 3, 4, 6, 7, 8}
    assert (c1.safe, c1.risky, c1.unfeasible) == ({1}, set(), {5})
    c2 = a2.classify(placed)
    assert c2.estimate == {2, 1}
    assert (c2.safe, c2.risky, c2.unfeasible) == ({3, 6}, set(), {7})
    c3 = a3.classify(placed)
    assert c3.estimate == {2, 1, 3, 6, 5, 7}
    assert (c3.safe, c3.risky, c3.unfeasible) == (set(), {4}, {8})


def test_risky_choice_observes_then_threshold_reallocation_on_the_shortest_path():
    a3 = agent(3, threshold_s=5.0)
    d = a3.decide({2}, 0.0)
    assert d == Observe(target=4, since_s=0.0)  # only a risky candidate: observe it
    assert a3.decide({2}, 4.9) == Observe(target=4, since_s=0.0)
    # still blocked after the threshold: take over the feasible dependency closest to brick 4
    assert a3.decide({2}, 5.0) == Execute(brick=3, kind="reallocated")
    # had brick 3 been placed in time, brick 4 would have been executed
    a3b = agent(3, threshold_s=5.0)
    a3b.decide({2}, 0.0)
    assert a3b.decide({2, 3}, 2.0) == Execute(brick=4, kind="risky")


def test_decision_policies():
    owner = {**OWNER, 7: 3}  # robot 3 owns 4, 7 and 8
    placed = {2, 3}
    def mk(**kw):
        return CommunicationlessAgent(3, AssemblyGraph(FIG9), owner, **kw)

    c = mk().classify(placed)
    assert (c.safe, c.risky, c.unfeasible) == ({4}, {7}, {8})
    assert mk(policy="cautious").decide(placed, 0.0) == Execute(brick=4, kind="safe")
    picks = {type(mk(policy="uniform", seed=s).decide(placed, 0.0)).__name__ for s in range(40)}
    assert picks == {"Execute", "Observe"}  # the paper's policy: either, with probability 1/2
    assert mk(policy="unblocking").decide(placed, 0.0) == Execute(brick=4, kind="safe")  # a tie: safe
    with pytest.raises(UnknownHeuristicError, match="uniform"):
        agent(1, policy="greedy")


def test_extension_after_own_subset_is_done():
    a1 = agent(1, threshold_s=3.0)
    done = {1, 2, 5}
    d = a1.decide(done, 10.0)
    assert isinstance(d, Observe) and OWNER[d.target] != 1
    assert a1.decide(done, 12.0) == d
    e = a1.decide(done, 13.0)
    assert e == Execute(brick=d.target, kind="extension")
    assert agent(1).decide(set(OWNER), 0.0) == Finished()


def test_no_message_passes_between_agents():
    """The robots' only input is the construction they observe through their own vehicle."""
    calls = []

    class Recorder:
        def __init__(self, v):
            self._v = v
            self.uav_id = v.uav_id

        def __getattr__(self, name):
            attr = getattr(self._v, name)
            if callable(attr):
                def wrapped(*a, **k):
                    calls.append(name)
                    return attr(*a, **k)
                return wrapped
            return attr

    cfg = MissionConfig(strategy="decentralized", seed=3)
    prep = prepare(cfg)
    loop = VirtualTimeLoop()
    try:
        async def go():
            clock = Clock()
            clock.start()
            site, vs = simulated_fleet(cfg, prep, clock)
            return await run_mission(cfg, vehicles=[Recorder(v) for v in vs], clock=clock, prepared=prep)
        r = loop.run_until_complete(go())
    finally:
        loop.close()
    assert r.complete
    # its own vehicle's actions only (deconflicted by default: the lanes also check the vehicle is alive while they
    # wait their turn, and land straight down at home)
    assert set(calls) <= {"start", "fly_to", "pick", "place", "observe_site", "drop", "health", "land", "cancel_pending",
                          "wait_point", "check_alive", "land_here"}
    assert "observe_site" in calls
    # the agents hold no reference to one another and get no planner
    agents_part = prep.partition("metis", 3)
    a = [CommunicationlessAgent(k, prep.graph, agents_part.assignment) for k in (1, 2, 3)]
    for x in a:
        assert not any(isinstance(v, CommunicationlessAgent) for v in vars(x).values())


@pytest.mark.parametrize("crash_at", [0.0, 15.0, 45.0, 90.0, 140.0])
@pytest.mark.parametrize("uav", [1, 2, 3])
def test_survivors_complete_the_wall_when_one_crashes(uav, crash_at):
    log = EventLog()
    r = simulate(MissionConfig(strategy="decentralized", crashes=(CrashSpec(uav, crash_at),), seed=uav), log=log)
    assert r.complete, r.end_reason
    order = [e["brick"] for e in log if e["event"] == "place_ok"]
    assert sorted(order) == sorted(OWNERS_ICUAS) and AssemblyGraph(load_structure("icuas2020")).is_order_valid(order)
    assert r.extra["premature_placements"] == 0


OWNERS_ICUAS = [b.id for b in load_structure("icuas2020").bricks]


@pytest.mark.parametrize("seed", range(5))
def test_all_healthy_no_brick_placed_twice(seed):
    log = EventLog()
    r = simulate(MissionConfig(strategy="decentralized", seed=seed), log=log)
    assert r.complete
    order = [e["brick"] for e in log if e["event"] == "place_ok"]
    assert len(order) == len(set(order)) == len(OWNERS_ICUAS)
    # no slot ever holds two bricks; a brick released over a slot filled meanwhile (two UAVs
    # passed the look-before-placing within one place action) falls, and is counted as dropped
    assert r.dropped_bricks == sum(1 for e in log if e["event"] == "dropped")
    assert r.dropped_bricks >= r.extra["releases_on_filled_slots"]
    fell = [e for e in log if e["event"] == "dropped" and e.get("reason") == "fell on release"]
    assert len(fell) == r.extra["releases_on_filled_slots"]


def test_threshold_trade_off_direction():
    def median(th, key):
        vals = sorted(simulate(MissionConfig(strategy="decentralized", threshold_s=th, seed=s)).summary()[key]
                      for s in range(30))
        return vals[len(vals) // 2]

    assert median(1.0, "reallocations") >= median(10.0, "reallocations")
    assert median(1.0, "makespan_s") <= median(10.0, "makespan_s")


@settings(max_examples=20, deadline=None)
@given(segments=st.integers(1, 3), layers=st.integers(1, 4), seed=st.integers(0, 500), uavs=st.integers(1, 4),
       threshold=st.sampled_from([1.0, 5.0]), policy=st.sampled_from(["uniform", "cautious", "unblocking"]),
       crash=st.booleans())
def test_property_generated_walls(segments, layers, seed, uavs, threshold, policy, crash):
    spec = f"gen:segments={segments},layers={layers},length=3.0,seed={seed}"
    crashes = (CrashSpec(1, 20.0),) if crash and uavs > 1 else ()
    log = EventLog()
    r = simulate(MissionConfig(structure=spec, uavs=uavs, strategy="decentralized", threshold_s=threshold,
                               policy=policy, seed=seed, crashes=crashes), log=log)
    assert r.complete, r.end_reason
    order = [e["brick"] for e in log if e["event"] == "place_ok"]
    g = AssemblyGraph(load_structure(spec))
    assert sorted(order) == sorted(g.deps) and g.is_order_valid(order)
    assert r.extra["premature_placements"] == 0


def test_progress_takeover_drops_fewer_bricks_and_still_survives_crashes():
    def mean_drops(takeover, crashes=(), structure="icuas2020"):
        # the takeover rules as calibrated, undeconflicted (deconflicted, the lanes wait over a brick's foot and drop
        # far fewer: 3.4 vs 6.15 on icuas2020, a ratio of 0.553)
        rs = [simulate(MissionConfig(structure=structure, strategy="decentralized", takeover=takeover, seed=s,
                                     crashes=crashes, deconflict=False, watch_separation=False)) for s in range(20)]
        assert all(r.complete for r in rs)
        return sum(r.dropped_bricks for r in rs) / len(rs)

    # measured (20 seeds): icuas2020 7.1 vs 14.6 drops; icuas2020-split 1.9 vs 5.0
    assert mean_drops("progress") < 0.55 * mean_drops("threshold")
    assert mean_drops("progress", structure="icuas2020-split") < 0.5 * mean_drops("threshold", structure="icuas2020-split")
    # with UAV 2 crashing at 40 s: fewer drops on the split wall (9.5 vs 12.3); on the connected
    # wall about as many (7.1 vs 6.8), and both complete
    crash = (CrashSpec(2, 40.0),)
    assert mean_drops("progress", crash, "icuas2020-split") < mean_drops("threshold", crash, "icuas2020-split")
    assert mean_drops("progress", crash) < 1.2 * mean_drops("threshold", crash)


def test_progress_takeover_waits_for_a_silent_owner():
    a3 = agent(3, threshold_s=5.0, takeover="progress", liveness_s=25.0)
    assert a3.decide({2}, 0.0) == Observe(target=4, since_s=0.0)
    # robot 2 (owner of brick 3) is silent, but not for long enough yet: keep observing
    assert a3.decide({2}, 10.0) == Observe(target=4, since_s=0.0)
    assert a3.presumed_failed(2, 25.0) and not a3.presumed_failed(2, 24.0)
    assert a3.decide({2}, 25.0) == Execute(brick=3, kind="reallocated")
    # an owner whose bricks keep appearing is not taken over
    b3 = agent(3, threshold_s=5.0, takeover="progress", liveness_s=25.0)
    b3.decide({2}, 0.0)
    b3.decide({2, 6}, 20.0)  # brick 6 (robot 2's) appeared at 20 s
    assert b3.decide({2, 6}, 30.0) == Observe(target=4, since_s=0.0)


def test_event_log_marks_completion_for_both_strategies():
    for strategy in ("centralized", "decentralized"):
        log = EventLog()
        r = simulate(MissionConfig(strategy=strategy, seed=1), log=log)
        [done] = log.of("done")
        assert done["t"] == pytest.approx(r.makespan_s, abs=1e-6)


def test_metis_partition_beats_sparse_and_layered_on_makespan():
    def median_makespan(method):
        ms = sorted(simulate(MissionConfig(strategy="decentralized", partition=method, seed=s)).makespan_s
                    for s in range(15))
        return ms[len(ms) // 2]

    metis = median_makespan("metis")
    assert metis < median_makespan("sparse") and metis < median_makespan("layered")


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), uavs=st.integers(1, 4), k=st.integers(0, 40))
def test_property_an_agent_with_open_bricks_always_has_a_candidate(seed, uavs, k):
    """Extension (own subset done) is only reached when S_i and R_i are empty; that happens
    exactly when the agent has no open brick left: the earliest open brick of its own, in
    topological order, is always safe or risky."""
    import random

    prep = prepare(MissionConfig(structure=f"gen:segments=2,layers=3,length=3.0,seed={seed % 50}", uavs=uavs))
    part = prep.partition("metis", uavs)
    order = prep.graph.topological_order()
    placed = set(order[: random.Random(seed).randint(0, len(order)) if k else 0])
    for u in range(1, uavs + 1):
        c = CommunicationlessAgent(u, prep.graph, part.assignment).classify(placed)
        own_open = part.bricks_of(u) - placed
        assert bool(own_open) == bool(c.safe or c.risky)

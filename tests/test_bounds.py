"""The per-run lower bound: computed in hindsight, never beaten by the run it is printed for."""

import random

import pytest

from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.bounds import hindsight_lower_bound
from skymason.mission.config import CrashSpec, MissionConfig, OutageSpec
from skymason.mission.events import EventLog
from skymason.mission.runner import simulate
from tests.helpers import G, wall


def test_bound_is_work_over_n_or_the_longest_chain():
    # one row of three greens: 2 (central) <- 1, 2 <- 3
    g = AssemblyGraph(wall([(0, 0.0, [G, G, G])], length=1.8))
    work = {1: (10.0, 2.0), 2: (10.0, 2.0), 3: (10.0, 2.0)}
    one = hindsight_lower_bound(g, work, 1)
    assert one.bound_s == pytest.approx(36.0) and one.work_s == pytest.approx(36.0)
    many = hindsight_lower_bound(g, work, 10)
    # the centre (12 s), then a neighbour placed after it (2 s more): 14 s
    assert many.bound_s == pytest.approx(14.0) and many.chain_s == pytest.approx(14.0)
    assert many.chain[0] == 2 and len(many.chain) == 2
    # a brick with no measured work (found placed, already there) needs nothing
    assert hindsight_lower_bound(g, {1: (10.0, 2.0)}, 1).bound_s == pytest.approx(12.0)
    with pytest.raises(ValueError):
        hindsight_lower_bound(g, work, 0)


@pytest.mark.parametrize("strategy,heuristic,risky", [
    ("centralized", "h0", False), ("centralized", "h1", False), ("centralized", "h3", True),
    ("centralized", "h4", True), ("decentralized", "h3", True),
])
def test_no_run_beats_its_own_bound(strategy, heuristic, risky):
    """100 seeds per row, 500 in all, with p drawn in [0, 0.5] and, in a third of the runs, a
    crash or an outage: the bound holds for every run (efficiency <= 1)."""
    rng = random.Random(f"bounds/{strategy}/{heuristic}/{risky}")
    worst = 0.0
    for seed in range(100):
        faults = {}
        k = rng.random()
        if k < 0.15:
            faults["crashes"] = (CrashSpec(rng.randint(1, 3), rng.uniform(5, 120)),)
        elif k < 0.33:
            faults["outages"] = (OutageSpec(rng.randint(1, 3), rng.uniform(5, 120), rng.uniform(2, 60)),)
        cfg = MissionConfig(strategy=strategy, heuristic=heuristic, risky=risky, seed=seed,
                            fail_prob=round(rng.uniform(0.0, 0.5), 2), **faults)
        r = simulate(cfg)
        assert r.complete, (cfg, r.end_reason)
        assert r.lower_bound_s <= r.makespan_s, (cfg, r.lower_bound_s, r.makespan_s)
        assert 0.0 < r.efficiency <= 1.0
        s = r.summary()
        assert s["lower_bound_s"] <= s["makespan_s"] and s["efficiency"] <= 1.0
        worst = max(worst, r.efficiency)
    assert worst > 0.5  # a bound, and not a useless one


def test_bound_counts_what_each_brick_needed():
    """With p = 0 and one UAV, nothing is wasted: the bound is the whole makespan."""
    log = EventLog()
    r = simulate(MissionConfig(uavs=1, fail_prob=0.0), log=log)
    assert r.lower_bound_s == pytest.approx(r.makespan_s, abs=1e-5)
    assert r.efficiency == pytest.approx(1.0, abs=1e-6)
    # the expected bound of the duration model is kept beside it
    assert r.expected_lower_bound_s is not None and r.summary()["expected_lower_bound_s"] > 0


def test_observed_placements_chain_from_the_last_attempt():
    """A UAV that places on what it sees may start as soon as the dependency is released,
    before its UAV's attempt ends: the chain then starts each step at the last attempt."""
    g = AssemblyGraph(wall([(0, 0.0, [G, G, G])], length=1.8))
    work = {1: (1.0, 2.0, 2.0), 2: (1.0, 6.0, 4.0), 3: (1.0, 2.0, 2.0)}
    # reported: the centre is done at 7 s, a neighbour 2 s later
    assert hindsight_lower_bound(g, work, 10).chain_s == pytest.approx(9.0)
    # seen: the centre may be on the wall from 7 - 4 = 3 s, its neighbour done from 5 s on;
    # the centre's own 7 s is then the longest chain
    seen = hindsight_lower_bound(g, work, 10, gated_on_reports=False)
    assert seen.chain_s == pytest.approx(7.0) and seen.chain == (2,)

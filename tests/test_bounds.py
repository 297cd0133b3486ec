"""The per-run lower bound: computed in hindsight, never beaten by the run it is printed for."""

import random

import pytest

from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.bounds import hindsight_lower_bound
from skymason.planner.durations import DurationModel
from skymason.planner.separation import Separation
from skymason.mission.config import CrashSpec, MissionConfig, OutageSpec
from skymason.mission.events import EventLog
from skymason.mission.runner import prepare, simulate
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
    crash or an outage: the bound holds for every run (efficiency <= 1). Undeconflicted (the
    paper's setting: deconflicted runs are test_no_deconflicted_run_beats_its_separated_bound's)."""
    rng = random.Random(f"bounds/{strategy}/{heuristic}/{risky}")
    worst = 0.0
    for seed in range(100):
        faults = {}
        k = rng.random()
        if k < 0.15:
            faults["crashes"] = (CrashSpec(rng.randint(1, 3), rng.uniform(5, 120)),)
        elif k < 0.33:
            faults["outages"] = (OutageSpec(rng.randint(1, 3), rng.uniform(5, 120), rng.uniform(2, 60)),)
        cfg = MissionConfig(strategy=strategy, heuristic=heuristic, risky=risky, seed=seed, deconflict=False,
                            watch_separation=False,  # (the bound is the point; watching 500 crowded runs is slow)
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


# -- with a separation: the busiest work zone ------------------------------------------------
SEP = Separation()  # 1.5 m radius, 2 m height


def test_zone_term_by_hand():
    """A row of three slots 0.6 m apart: every pair conflicts (closer than 3 m, same height).
    The releases go one at a time, each after the least flight out of the previous one's
    volume from any other slot of the row: 3 m - 1.2 m (the far one) at 2 m/s."""
    g = AssemblyGraph(wall([(0, 0.0, [G, G, G])], length=1.8))
    model = DurationModel(cruise_speed_m_s=2.0, place_s=4.0)
    work = {1: (10.0, 5.0, 5.0), 2: (10.0, 5.0, 5.0), 3: (10.0, 5.0, 5.0)}
    b = hindsight_lower_bound(g, work, 10, separation=SEP, model=model)
    # the centre ends at 15 s at the earliest (its release from 11 s on); three releases of
    # 4 s, two transitions of 0.9 s; after the last one nothing is left to do (a side)
    assert b.zone == (1, 2, 3) and b.zone_s == pytest.approx(11.0 + 12.0 + 1.8)
    assert b.bound_s == pytest.approx(b.zone_s) and b.chain_s == pytest.approx(20.0)
    # the same UAV would fetch in between: a fetch shorter than the flight caps it
    quick = {k: (0.5, 5.0, 5.0) for k in work}
    assert hindsight_lower_bound(g, quick, 10, separation=SEP, model=model).zone_s == pytest.approx(1.5 + 12.0 + 1.0)
    # no flights (a UAV may have left the air), and a release no longer than its last attempt
    assert hindsight_lower_bound(g, work, 10, separation=SEP, model=model, transitions=False).zone_s == \
        pytest.approx(11.0 + 12.0)
    short = {k: (10.0, 5.0, 3.0) for k in work}
    assert hindsight_lower_bound(g, short, 10, separation=SEP, model=model, transitions=False).zone_s == \
        pytest.approx(12.0 + 9.0)
    # slots further apart than the separation: no zone; and the model is needed
    assert hindsight_lower_bound(g, work, 10, separation=Separation(0.2, 2.0), model=model).zone_s == 0.0
    with pytest.raises(ValueError, match="model"):
        hindsight_lower_bound(g, work, 10, separation=SEP)


def _bounds(cfg, r):
    prep = prepare(cfg)
    work = {w.brick: (w.fetch_s, w.place_s, w.last_attempt_s) for st in r.per_uav for w in st.work}
    kw = dict(gated_on_reports=cfg.strategy == "centralized")
    plain = hindsight_lower_bound(prep.graph, work, cfg.uavs, **kw)
    sep = hindsight_lower_bound(prep.graph, work, cfg.uavs, separation=Separation(cfg.separation_m, cfg.separation_height_m),
                                model=prep.model, transitions=not any(st.lost for st in r.per_uav), **kw)
    return plain, sep


WALLS = ("icuas2020", "mbzirc2020", "gen:segments=2,layers=3,length=2.4,seed=3", "gen:segments=1,layers=4,length=3.0,seed=5")


@pytest.mark.parametrize("strategy", ["centralized", "decentralized"])
def test_no_deconflicted_run_beats_its_separated_bound(strategy):
    """Deconflicted runs (seeds, walls, 2 to 10 UAVs, p in [0, 0.4], some with an outage or
    a crash) keep their protected volumes apart, and none ends before the bound with the
    busiest work zone, which is never below the bound without it."""
    rng = random.Random(f"bounds/separated/{strategy}")
    runs = 0
    for seed in range(14):
        s = WALLS[seed % len(WALLS)]
        n = rng.choice((2, 3, 5, 10) if s != "mbzirc2020" else (3, 5))
        faults = {}
        k = rng.random()
        if k < 0.15:
            faults["crashes"] = (CrashSpec(rng.randint(1, n), rng.uniform(5, 60)),)
        elif k < 0.3:
            faults["outages"] = (OutageSpec(rng.randint(1, n), rng.uniform(5, 60), rng.uniform(2, 30)),)
        cfg = MissionConfig(structure=s, uavs=n, strategy=strategy, seed=seed, deconflict=True,
                            fail_prob=round(rng.choice((0.0, rng.uniform(0.0, 0.4))), 2), **faults)
        r = simulate(cfg)
        if not r.complete:
            continue
        runs += 1
        assert r.separation_losses == 0, cfg
        plain, sep = _bounds(cfg, r)
        assert plain.bound_s <= sep.bound_s <= r.makespan_s, (cfg, plain, sep, r.makespan_s)
        # the run's printed bound is one of the two (the runner passes the separation, or not yet)
        assert r.lower_bound_s in (pytest.approx(plain.bound_s), pytest.approx(sep.bound_s))
        assert sep.zone_s > 0.0 and len(sep.zone) >= 2
    assert runs >= 10


def test_the_zone_term_binds_runs_that_lose_separation():
    """Not a vacuous term: an undeconflicted run of five UAVs on the L, which loses
    separation at the wall, ends well before the zone term (the 23 slots all conflict)."""
    cfg = MissionConfig(uavs=5, fail_prob=0.0, deconflict=False)
    r = simulate(cfg)
    plain, sep = _bounds(cfg, r)
    assert r.separation_losses > 0 and plain.bound_s <= r.makespan_s
    assert len(sep.zone) == 23 and sep.zone_s > r.makespan_s + 10.0

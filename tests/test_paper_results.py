"""The paper's findings (section VI, Table I) on the rebuilt icuas2020 wall, on a reduced number
of runs: cautious allocation leaves the UAVs waiting; risky allocations cut the execution
time by about a third."""

import statistics

from skymason.mission.config import MissionConfig
from skymason.mission.runner import simulate

RUNS = 24


def rows(runs=RUNS, **kw):
    # the paper's experiments ignore collisions: undeconflicted, as --preset paper flies them
    res = [simulate(MissionConfig(seed=s, deconflict=False, watch_separation=False, **kw)) for s in range(runs)]
    assert all(r.complete for r in res)
    return statistics.median(r.makespan_s for r in res), statistics.median(r.active_ratio for r in res)


def test_table1_shape_cautious_waits_risky_cuts_a_third():
    cautious_mk, cautious_ar = rows(heuristic="h3", risky=False)
    risky_mk, risky_ar = rows(heuristic="h3", risky=True)
    # paper: 249 s at 66 % active -> 169 s at 88 %
    assert cautious_ar < 0.72 and risky_ar > 0.85
    assert risky_mk < 0.75 * cautious_mk
    # and the scale: within 10 % of the paper's figures
    assert 0.9 * 249 < cautious_mk < 1.1 * 249 and 0.9 * 169 < risky_mk < 1.1 * 169


def test_the_default_strategy_beats_h3_with_risky_allocations():
    # on the README's 100 seeds: the two are close (about 1 s and half a point of activity),
    # so fewer seeds can tie on the active ratio
    default_mk, default_ar = rows(100)
    h3_mk, h3_ar = rows(100, heuristic="h3", risky=True)
    assert default_mk < h3_mk and default_ar > h3_ar

"""The optimal reference schedule (planner.optimal) against brute force and the simulator."""

import itertools
import math
import sys

import pytest

from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.durations import DurationModel, slot_approach, stock_hover
from skymason.planner.errors import SkymasonError
from skymason.planner.geometry import Ned
from skymason.planner.optimal import (
    ScheduledTask, ScheduleError, SolverUnavailableError, check_schedule, earliest_schedule, solve_optimal,
)
from skymason.planner.separation import Separation
from skymason.mission.config import MissionConfig
from skymason.mission.events import EventLog
from skymason.mission.optimal_experiment import format_optimal, optimal_experiment
from skymason.mission.runner import prepare, simulate, spawn_point
from tests.helpers import G, R, wall

ROW = wall([(0, 0.0, [G, G, G])])  # the middle brick first, then its two neighbours
TWO_LAYERS = wall([(0, 0.0, [G, G, G]), (1, 0.3, [G, G])])  # 5 bricks
MIXED = wall([(0, 0.0, [R, G, G, R]), (1, 0.3, [G, G])], length=2.4)  # 6 bricks


def spawns(structure, n):
    return [spawn_point(structure, k, n) for k in range(1, n + 1)]


def brute_force(structure, model, spawn):
    """The optimal makespan by enumerating every assignment and every order per UAV, each
    timed earliest-start from first principles (this test's own timing, not the module's)."""
    graph = AssemblyGraph(structure)
    hover = stock_hover(structure, model.hover_m)
    ids = [b.id for b in structure.bricks]
    n = len(spawn)

    def timed(orders):
        end: dict[int, float] = {}
        pos = [0] * n  # next task of each UAV
        free = [0.0] * n
        here = list(spawn)
        progress = True
        while progress:
            progress = False
            for u in range(n):
                if pos[u] == len(orders[u]):
                    continue
                b = orders[u][pos[u]]
                if any(d not in end for d in graph.deps[b]):
                    continue
                brick = structure.brick(b)
                safe, approach = structure.safe_point(brick), slot_approach(brick, model.approach_m)
                ready = free[u] + model.flight_s(here[u], hover) + model.pick_s + model.flight_s(hover, safe)
                start = max([ready] + [end[d] for d in graph.deps[b]])
                end[b] = start + model.flight_s(safe, approach) + model.place_s
                free[u], here[u] = end[b], approach
                pos[u] += 1
                progress = True
        return max(end.values()) if len(end) == len(ids) else math.inf

    best = math.inf
    for assign in itertools.product(range(n), repeat=len(ids)):
        groups = [[b for b, u in zip(ids, assign) if u == k] for k in range(n)]
        for orders in itertools.product(*(itertools.permutations(g) for g in groups)):
            best = min(best, timed(orders))
    return best


MODEL = DurationModel(fail_prob=0.0)
ODD = DurationModel(cruise_speed_m_s=1.3, pick_s=2.7, place_s=6.1, fail_prob=0.0, hover_m=1.5, approach_m=0.8)


def far_spawns(structure, n):
    """UAV 1 by the stock, the others far away (so not every UAV is worth using)."""
    st = structure.stock
    return [Ned(st.north_m - 3.0, st.east_m, 0.0)] + [Ned(st.north_m - 30.0 * k, st.east_m, 0.0) for k in range(1, n)]


CASES = [(ROW, MODEL, 1, spawns), (ROW, MODEL, 2, spawns), (ROW, ODD, 2, spawns), (TWO_LAYERS, MODEL, 2, spawns),
         (TWO_LAYERS, ODD, 3, spawns), (MIXED, MODEL, 2, spawns), (TWO_LAYERS, MODEL, 3, far_spawns)]


@pytest.mark.parametrize("greedy", [True, False], ids=["greedy-start", "solver-only"])
@pytest.mark.parametrize("structure, model, n, where", CASES)
def test_cp_sat_finds_the_brute_force_optimum(structure, model, n, where, greedy):
    spawn = where(structure, n)
    graph = AssemblyGraph(structure)
    r = solve_optimal(graph, model, n, spawn=spawn, time_limit_s=10.0, greedy=greedy)
    assert r.status == "optimal"
    assert r.makespan_s == pytest.approx(brute_force(structure, model, spawn), abs=1e-3)
    assert r.bound_s <= r.makespan_s
    assert r.makespan_s - r.bound_s < 0.05  # only the millisecond rounding between them
    assert check_schedule(graph, model, spawn, r.schedule) == pytest.approx(r.makespan_s, abs=1e-9)
    assert sorted(b for tasks in r.orders for b in tasks) == sorted(graph.deps)


def test_one_uav_does_every_brick_in_a_valid_order():
    graph = AssemblyGraph(ROW)
    r = solve_optimal(graph, MODEL, 1, spawn=spawns(ROW, 1), time_limit_s=5.0)
    (order,) = r.orders
    assert graph.is_order_valid(order) and len(order) == 3


@pytest.mark.parametrize("n", [2, 3])
def test_the_circuit_formulation_agrees(n):
    graph = AssemblyGraph(MIXED)
    spawn = spawns(MIXED, n)
    a = solve_optimal(graph, MODEL, n, spawn=spawn, time_limit_s=10.0, formulation="intervals", greedy=False)
    b = solve_optimal(graph, MODEL, n, spawn=spawn, time_limit_s=10.0, formulation="circuit", greedy=False)
    assert a.status == b.status == "optimal"
    assert a.makespan_s == pytest.approx(b.makespan_s, abs=1e-3)
    assert a.bound_s == pytest.approx(b.bound_s, abs=1e-3)


def test_bound_never_exceeds_the_schedule_on_a_larger_wall():
    prep = prepare(MissionConfig(structure="gen:segments=2,layers=3,length=2.4,seed=3", fail_prob=0.0))
    n = 3
    spawn = spawns(prep.structure, n)
    r = solve_optimal(prep.graph, prep.model, n, spawn=spawn, time_limit_s=3.0)
    assert r.status in ("optimal", "feasible")
    assert 0.0 < r.bound_s <= r.makespan_s <= r.heuristic_makespan_s + 1e-9
    assert r.bound_s >= prep.graph.critical_path(prep.model)[1] - 1e-3  # at least the p = 0 critical path
    assert check_schedule(prep.graph, prep.model, spawn, r.schedule) == pytest.approx(r.makespan_s)
    assert r.wall_time_s < 30.0


def test_a_hint_is_used_and_a_bad_hint_rejected():
    graph = AssemblyGraph(TWO_LAYERS)
    spawn = spawns(TWO_LAYERS, 2)
    order = graph.topological_order()
    r = solve_optimal(graph, MODEL, 2, spawn=spawn, time_limit_s=5.0, hint=[order, []])
    one_uav = check_schedule(graph, MODEL, spawn, earliest_schedule(graph, MODEL, spawn, [order, []]))
    assert r.makespan_s <= r.heuristic_makespan_s <= one_uav
    with pytest.raises(ScheduleError, match="twice"):
        solve_optimal(graph, MODEL, 2, spawn=spawn, hint=[order, order[:1]])
    with pytest.raises(ScheduleError, match="contradict"):
        solve_optimal(graph, MODEL, 2, spawn=spawn, hint=[list(reversed(order)), []])


def test_check_schedule_rejects_broken_schedules():
    graph = AssemblyGraph(ROW)
    spawn = spawns(ROW, 2)
    good = [list(t) for t in solve_optimal(graph, MODEL, 2, spawn=spawn, time_limit_s=5.0).schedule]
    assert check_schedule(graph, MODEL, spawn, good) > 0
    busy = next(u for u, tasks in enumerate(good) if len(tasks) >= 2)
    idle = 1 - busy

    missing = [list(t) for t in good]
    missing[busy] = missing[busy][:-1]
    with pytest.raises(ScheduleError, match="no UAV"):
        check_schedule(graph, MODEL, spawn, missing)

    twice = [list(t) for t in good]
    twice[idle] = twice[idle] + [twice[busy][-1]]
    with pytest.raises(ScheduleError, match="twice"):
        check_schedule(graph, MODEL, spawn, twice)

    overlap = [list(t) for t in good]
    first, second = overlap[busy][0], overlap[busy][1]
    overlap[busy][1] = ScheduledTask(second.brick, first.place_end_s - 1.0, second.place_start_s, second.place_end_s)
    with pytest.raises(ScheduleError, match="before its previous task ended"):
        check_schedule(graph, MODEL, spawn, overlap)

    short = [list(t) for t in good]
    t = short[busy][0]
    short[busy][0] = ScheduledTask(t.brick, t.fetch_start_s, t.place_start_s, t.place_start_s + 0.5)
    with pytest.raises(ScheduleError, match="the place takes"):
        check_schedule(graph, MODEL, spawn, short)

    fast = [list(t) for t in good]
    t = fast[busy][0]
    fast[busy][0] = ScheduledTask(t.brick, t.fetch_start_s, t.fetch_start_s + 1.0, t.place_end_s)
    with pytest.raises(ScheduleError, match="flights and pick take"):
        check_schedule(graph, MODEL, spawn, fast)

    # each UAV's legs are fine, but a side brick is placed while the middle one is not yet
    (middle,) = [b for b in graph.deps if not graph.deps[b]]
    side = next(b for b in graph.deps if b != middle)
    rest = [b for b in graph.deps if b not in (middle, side)]
    early = earliest_schedule(graph, MODEL, spawn, [[middle], [side, *rest]])
    ready = [list(x) for x in early]
    s0 = ready[1][0]
    ready[1][0] = ScheduledTask(side, 0.0, s0.place_start_s - 4.0, s0.place_end_s - 4.0)
    with pytest.raises(ScheduleError, match="dependency"):
        check_schedule(graph, MODEL, spawn, ready)

    with pytest.raises(ScheduleError, match="2 UAVs"):
        check_schedule(graph, MODEL, spawn, good[:1])


def test_without_ortools_the_error_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "ortools.sat.python", None)  # any import of it fails
    graph = AssemblyGraph(ROW)
    with pytest.raises(SolverUnavailableError, match=r"pip install 'skymason\[opt\]'") as e:
        solve_optimal(graph, MODEL, 1, spawn=spawns(ROW, 1))
    assert isinstance(e.value, SkymasonError)


def test_simulated_runs_replay_within_their_makespan():
    """The simulator and earliest_schedule agree on timing: the simulated orders, re-timed
    earliest-start, end no later than the simulated run (two implementations, one model)."""
    for cfg in (MissionConfig(structure=MIXED, uavs=2, fail_prob=0.0, heuristic="h3", risky=True, deconflict=False),
                MissionConfig(structure=MIXED, uavs=3, fail_prob=0.0, strategy="decentralized", deconflict=False)):
        prep = prepare(cfg)
        log = EventLog()
        res = simulate(cfg, log=log)
        orders = [[r["brick"] for r in log.of("place_ok") if r["uav"] == k] for k in range(1, cfg.uavs + 1)]
        spawn = spawns(prep.structure, cfg.uavs)
        replay = check_schedule(prep.graph, prep.model, spawn, earliest_schedule(prep.graph, prep.model, spawn, orders))
        assert res.complete and replay <= res.makespan_s + 1e-6


def test_no_strategy_beats_the_solver_bound():
    rows = optimal_experiment(structures=(TWO_LAYERS,), uav_counts=(2, 3), time_limit_s=5.0, deconflict=False)
    strategies = [r for r in rows if r["strategy"] != "cp-sat"]
    assert len(strategies) == 2 * 11  # h0..h4 safe and risky, and the communication-less one
    for r in strategies:
        assert r["makespan_s"] is not None, r["label"]
        assert r["makespan_s"] >= r["bound_s"] - 1e-6, r
        assert r["consistent"]
        # the best simulated schedule was handed to the solver: nothing found is worse
        assert r["makespan_s"] >= r["best_s"] - 1e-6, r
        assert r["vs_best"] >= 1.0 - 1e-6 and r["vs_bound"] >= r["vs_best"] - 1e-12
    text = format_optimal(rows)
    assert "communication-less" in text and "h3 risky" in text and "bound" in text


# -- with a separation (deconfliction's protected volumes) ---------------------------------
SEP = Separation()  # 1.5 m radius, 2 m height: 3 m apart horizontally or 2 m vertically


def brute_force_separated(structure, model, spawn, sep, exclusive, clearance):
    """The optimal makespan with a separation, by enumerating every assignment and every
    total order of the bricks (any schedule, its bricks sorted by when their exclusive
    stretches start, is no better than the earliest timing of that order), timed from first
    principles: the exclusive stretch of b (the gated part, or the place) starts after those
    of the earlier bricks at conflicting slots, plus the clearance."""
    graph = AssemblyGraph(structure)
    hover = stock_hover(structure, model.hover_m)
    bricks = {b.id: b for b in structure.bricks}
    ids = sorted(bricks)
    at = {b: slot_approach(bricks[b], model.approach_m) for b in ids}
    safe = {b: structure.safe_point(bricks[b]) for b in ids}
    lead = {b: model.flight_s(safe[b], at[b]) if exclusive == "place" else 0.0 for b in ids}

    def gap(a, b):
        if clearance == "full":
            return sep.horizontal_m / model.cruise_speed_m_s
        if clearance == "least":
            p, q = at[a], at[b]
            d = min(sep.horizontal_m - math.hypot(p.north_m - q.north_m, p.east_m - q.east_m),
                    sep.height_m - abs(p.down_m - q.down_m))
            return d / model.cruise_speed_m_s
        return 0.0

    best = math.inf
    n = len(spawn)
    for order in itertools.permutations(ids):
        pos = {b: i for i, b in enumerate(order)}
        if any(pos[d] > pos[b] for b in ids for d in graph.deps[b]):
            continue
        for assign in itertools.product(range(n), repeat=len(ids)):
            free, here, end = [0.0] * n, list(spawn), {}
            for b in order:
                u = assign[ids.index(b)]
                ready = free[u] + model.flight_s(here[u], hover) + model.pick_s + model.flight_s(hover, safe[b])
                start = max([ready] + [end[d] for d in graph.deps[b]]
                            + [end[a] + gap(a, b) - lead[b] for a in end if sep.overlap(at[a], at[b])])
                end[b] = start + model.flight_s(safe[b], at[b]) + model.place_s
                free[u], here[u] = end[b], at[b]
            best = min(best, max(end.values()))
    return best


def exclusive_stretches_apart(structure, model, schedule, sep, exclusive="gated", clearance="none"):
    """This test's own check of a schedule: no two exclusive stretches at slots whose approach
    points are within the separation overlap (or come closer than the clearance)."""
    span = {}
    for tasks in schedule:
        for t in tasks:
            b = structure.brick(t.brick)
            lead = model.flight_s(structure.safe_point(b), slot_approach(b, model.approach_m)) if exclusive == "place" else 0
            span[t.brick] = (t.place_start_s + lead, t.place_end_s, slot_approach(b, model.approach_m))
    worst = math.inf
    for a, b in itertools.combinations(sorted(span), 2):
        (s0, e0, p), (s1, e1, q) = span[a], span[b]
        if sep.overlap(p, q):
            c = {"none": 0.0, "full": sep.horizontal_m / model.cruise_speed_m_s}.get(clearance)
            if c is None:
                c = min(sep.horizontal_m - math.hypot(p.north_m - q.north_m, p.east_m - q.east_m),
                        sep.height_m - abs(p.down_m - q.down_m)) / model.cruise_speed_m_s
            worst = min(worst, max(s1 - e0, s0 - e1) - c)  # >= 0: one ends (and clears) before the other starts
    return worst


SEPARATED = [
    (ROW, MODEL, 2, SEP, "gated", "none"), (TWO_LAYERS, MODEL, 2, SEP, "gated", "none"),
    (TWO_LAYERS, ODD, 3, SEP, "place", "least"), (MIXED, MODEL, 2, Separation(0.4, 0.25), "gated", "least"),
    (TWO_LAYERS, MODEL, 2, Separation(0.35, 0.5), "place", "full"), (MIXED, MODEL, 2, SEP, "gated", "full"),
    (MIXED, ODD, 2, Separation(0.4, 0.25), "place", "none"),
]


@pytest.mark.parametrize("structure, model, n, sep, exclusive, clearance", SEPARATED)
def test_cp_sat_with_a_separation_finds_the_brute_force_optimum(structure, model, n, sep, exclusive, clearance):
    spawn = spawns(structure, n)
    graph = AssemblyGraph(structure)
    kw = dict(separation=sep, exclusive=exclusive, clearance=clearance)
    r = solve_optimal(graph, model, n, spawn=spawn, time_limit_s=10.0, **kw)
    assert r.status == "optimal" and r.separation == sep and r.cliques >= 1
    assert r.makespan_s == pytest.approx(brute_force_separated(structure, model, spawn, sep, exclusive, clearance), abs=1e-3)
    assert r.bound_s <= r.makespan_s and r.makespan_s - r.bound_s < 0.05
    assert check_schedule(graph, model, spawn, r.schedule, **kw) == pytest.approx(r.makespan_s, abs=1e-9)
    assert exclusive_stretches_apart(structure, model, r.schedule, sep, exclusive, clearance) >= -1e-9
    # never better than without the separation
    free = solve_optimal(graph, model, n, spawn=spawn, time_limit_s=10.0)
    assert r.makespan_s >= free.makespan_s - 1e-9


def test_a_separation_nobody_comes_close_to_changes_nothing():
    graph = AssemblyGraph(MIXED)
    spawn = spawns(MIXED, 2)
    tiny = Separation(0.01, 0.01)
    a = solve_optimal(graph, MODEL, 2, spawn=spawn, time_limit_s=10.0)
    b = solve_optimal(graph, MODEL, 2, spawn=spawn, time_limit_s=10.0, separation=tiny, clearance="full")
    assert b.cliques == 0 and a.makespan_s == pytest.approx(b.makespan_s, abs=1e-9)


def test_deconflicted_icuas2020_reference_figures():
    """The figures of an independent CP-SAT model (3 and 5 UAVs, p = 0, the runner's spawn
    points): 162.9 s, proven optimal, with approach flight and place exclusive and a whole
    separation distance flown out between them; without that clearance the clique of the 23
    slots (every pair of the L's approach points is within 3 m and 2 m) still bounds it."""
    prep = prepare(MissionConfig(structure="icuas2020", fail_prob=0.0))
    for n in (3, 5):
        spawn = spawns(prep.structure, n)
        r = solve_optimal(prep.graph, prep.model, n, spawn=spawn, time_limit_s=20.0, separation=SEP, clearance="full")
        assert r.status == "optimal" and r.cliques == 1
        assert r.makespan_s == pytest.approx(162.9, abs=0.05) and r.bound_s == pytest.approx(162.9, abs=0.05)
        assert check_schedule(prep.graph, prep.model, spawn, r.schedule, separation=SEP, clearance="full") == \
            pytest.approx(r.makespan_s)
        assert exclusive_stretches_apart(prep.structure, prep.model, r.schedule, SEP, "gated", "full") >= -1e-9
    # 5 UAVs, no clearance: the 23 gated parts one after the other, from the first that can start
    r = solve_optimal(prep.graph, prep.model, 5, spawn=spawns(prep.structure, 5), time_limit_s=20.0, separation=SEP)
    gated = sum(prep.model.flight_s(prep.structure.safe_point(b), slot_approach(b)) + prep.model.place_s
                for b in prep.structure.bricks)
    assert r.status == "optimal" and gated + 5.0 < r.makespan_s < gated + 10.0  # 120.9 s of gated parts, 129.9 s
    assert exclusive_stretches_apart(prep.structure, prep.model, r.schedule, SEP) >= -1e-9


def test_check_schedule_rejects_conflicting_places():
    graph = AssemblyGraph(ROW)
    spawn = spawns(ROW, 3)
    free = solve_optimal(graph, MODEL, 3, spawn=spawn, time_limit_s=5.0)  # both sides at once, after the middle
    assert exclusive_stretches_apart(ROW, MODEL, free.schedule, SEP) < 0
    with pytest.raises(ScheduleError, match="overlap"):
        check_schedule(graph, MODEL, spawn, free.schedule, separation=SEP)
    sep = solve_optimal(graph, MODEL, 3, spawn=spawn, time_limit_s=5.0, separation=SEP)
    check_schedule(graph, MODEL, spawn, sep.schedule, separation=SEP)
    assert sep.makespan_s > free.makespan_s + 4.0  # a side waits for the other's gated part
    # back to back is not enough with a clearance
    tight = [list(t) for t in sep.schedule]
    assert exclusive_stretches_apart(ROW, MODEL, tight, SEP) < 1e-6
    with pytest.raises(ScheduleError, match="clearance"):
        check_schedule(graph, MODEL, spawn, tight, separation=SEP, clearance="full")
    with pytest.raises(ValueError, match="clearance"):
        check_schedule(graph, MODEL, spawn, tight, separation=SEP, clearance="some")
    with pytest.raises(ValueError, match="exclusive"):
        solve_optimal(graph, MODEL, 3, spawn=spawn, separation=SEP, exclusive="pick")
    # the earliest schedule of the same orders with a separation respects it
    early = earliest_schedule(graph, MODEL, spawn, free.orders, separation=SEP, clearance="least")
    check_schedule(graph, MODEL, spawn, early, separation=SEP, clearance="least")


def test_deconflicted_experiment_rows():
    rows = optimal_experiment(structures=(TWO_LAYERS,), uav_counts=(2,), time_limit_s=5.0, deconflict="gated")
    solver = [r for r in rows if r["strategy"] == "cp-sat"]
    assert len(solver) == 1 and solver[0]["deconflict"] == "gated" and solver[0]["cliques"] >= 1
    assert solver[0]["bound_s"] <= solver[0]["best_s"]
    free = optimal_experiment(structures=(TWO_LAYERS,), uav_counts=(2,), time_limit_s=5.0, deconflict=False)
    assert free[0]["deconflict"] is None and free[0]["best_s"] <= solver[0]["best_s"] + 1e-9
    for r in rows:
        if r["strategy"] != "cp-sat":
            assert r["makespan_s"] is not None and r["separation_losses"] == 0, r
            assert r["consistent"] and r["vs_bound"] >= 1.0
    assert "deconflicted (separation model: gated)" in format_optimal(rows)
    with pytest.raises(ValueError, match="deconfliction model"):
        optimal_experiment(structures=(TWO_LAYERS,), uav_counts=(2,), deconflict="both")


def test_the_circuit_formulation_agrees_with_a_separation():
    graph = AssemblyGraph(MIXED)
    spawn = spawns(MIXED, 2)
    kw = dict(separation=Separation(0.4, 0.25), clearance="least", time_limit_s=10.0, greedy=False)
    a = solve_optimal(graph, MODEL, 2, spawn=spawn, formulation="intervals", **kw)
    b = solve_optimal(graph, MODEL, 2, spawn=spawn, formulation="circuit", **kw)
    assert a.status == b.status == "optimal"
    assert a.makespan_s == pytest.approx(b.makespan_s, abs=1e-3)


def test_mbzirc2020_cliques_are_kept_apart():
    """46 slots in 19 maximal cliques (up to 12 slots: a 3 m stretch of wall, both layers):
    the schedule found in a few seconds keeps every clique's gated parts apart, and is no
    better than 284.9 s, the bound a 30 s search proves (3 UAVs, the runner's spawn points)."""
    prep = prepare(MissionConfig(structure="mbzirc2020", fail_prob=0.0))
    spawn = spawns(prep.structure, 3)
    r = solve_optimal(prep.graph, prep.model, 3, spawn=spawn, time_limit_s=3.0, separation=SEP)
    assert r.cliques == 19 and r.status in ("optimal", "feasible")
    assert 280.0 < r.bound_s <= r.makespan_s and r.makespan_s > 284.9
    assert check_schedule(prep.graph, prep.model, spawn, r.schedule, separation=SEP) == pytest.approx(r.makespan_s)
    assert exclusive_stretches_apart(prep.structure, prep.model, r.schedule, SEP) >= -1e-9

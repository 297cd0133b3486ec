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
    for cfg in (MissionConfig(structure=MIXED, uavs=2, fail_prob=0.0, heuristic="h3", risky=True),
                MissionConfig(structure=MIXED, uavs=3, fail_prob=0.0, strategy="decentralized")):
        prep = prepare(cfg)
        log = EventLog()
        res = simulate(cfg, log=log)
        orders = [[r["brick"] for r in log.of("place_ok") if r["uav"] == k] for k in range(1, cfg.uavs + 1)]
        spawn = spawns(prep.structure, cfg.uavs)
        replay = check_schedule(prep.graph, prep.model, spawn, earliest_schedule(prep.graph, prep.model, spawn, orders))
        assert res.complete and replay <= res.makespan_s + 1e-6


def test_no_strategy_beats_the_solver_bound():
    rows = optimal_experiment(structures=(TWO_LAYERS,), uav_counts=(2, 3), time_limit_s=5.0)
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

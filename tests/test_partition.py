"""Offline task allocation (paper section V-A): eq. 10 counts, methods, balance, scale."""

from __future__ import annotations

import networkx as nx
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.durations import DurationModel
from skymason.planner.errors import SkymasonError
from skymason.planner.library import generate_wall, load_structure
from skymason.planner.partition import (
    Partition,
    PartitionError,
    conn_of_set,
    direct_interdependencies,
    eq10,
    eq10_terms,
    indirect_interdependencies,
    interdependencies,
    make_partition,
    partition_methods,
)
from tests.helpers import G, R, wall

MODEL = DurationModel()
METHODS = list(partition_methods())


def brute_force(g: nx.DiGraph, a: dict[int, int]) -> tuple[int, int, int]:
    """(eq10, direct, indirect) straight from the definitions, one search per brick."""
    uavs = set(a.values())
    e10 = 0
    for i in uavs:
        A = {b for b in g if a[b] == i}
        conn = set().union(*(nx.descendants(g, b) for b in A)) if A else set()
        e10 += len(conn - A)
    direct = sum(1 for u, v in g.edges if a[u] != a[v])
    indirect = sum(1 for u in g for v in nx.descendants(g, u) if a[u] != a[v] and not g.has_edge(u, v))
    return e10, direct, indirect


def assert_complete(p: Partition, g: AssemblyGraph | nx.DiGraph, n: int) -> None:
    nodes = set(g.graph if isinstance(g, AssemblyGraph) else g)
    assert set(p.assignment) == nodes
    assert all(1 <= u <= n for u in p.assignment.values())
    assert p.n == n
    assert set().union(*(p.bricks_of(u) for u in p.uavs)) == nodes
    assert sum(len(p.bricks_of(u)) for u in p.uavs) == len(nodes)
    p.check_complete(nodes)


# -- hand counts -------------------------------------------------------------------------
def two_rows() -> AssemblyGraph:
    # layer 0: [G G G G] = 1..4 (central 2); layer 1 staggered: [R G G G R] = 5..9 (central 7)
    return AssemblyGraph(wall([(0, 0.0, [G, G, G, G]), (1, 0.0, [R, G, G, G, R])]))


def test_two_rows_graph_is_the_one_counted_by_hand():
    g = two_rows()
    assert set(g.graph.edges) == {
        (5, 1), (6, 1), (6, 2), (7, 2), (7, 3), (8, 3), (8, 4), (9, 4),  # support
        (1, 2), (3, 2), (4, 3), (5, 6), (6, 7), (9, 8), (8, 7),  # rows grow from the centre
    }


def test_hand_counts_layered_allocation():
    # Fig. 7 case B in miniature: UAV 1 the bottom row, UAV 2 the top row.
    g = two_rows()
    a = {1: 1, 2: 1, 3: 1, 4: 1, 5: 2, 6: 2, 7: 2, 8: 2, 9: 2}
    # conn(A_1) = {2, 3} ⊆ A_1; conn(A_2) ⊇ the whole bottom row
    assert eq10_terms(g, a) == {1: 0, 2: 4}
    assert eq10(g, a) == 4
    assert direct_interdependencies(g, a) == 8  # the 8 support arcs
    # non-arc pairs (top, bottom): 6->3, 5->2, 5->3, 8->2, 9->2, 9->3
    assert indirect_interdependencies(g, a) == 6
    r = interdependencies(g, Partition(a, 2), MODEL)
    assert (r.eq10, r.direct, r.indirect) == (4, 8, 6)
    assert dict(r.eq10_terms) == {1: 0, 2: 4}


def test_hand_counts_left_right_allocation():
    g = two_rows()
    a = {1: 1, 2: 1, 5: 1, 6: 1, 3: 2, 4: 2, 7: 2, 8: 2, 9: 2}
    # conn(A_1) = {1, 2, 3, 6, 7} -> {3, 7} foreign; conn(A_2) = {2, 3, 4, 7, 8} -> {2}
    assert eq10_terms(g, a) == {1: 2, 2: 1}
    assert direct_interdependencies(g, a) == 3  # (6, 7), (7, 2), (3, 2)
    # 5->7, 5->3, 6->3, 4->2, 8->2, 9->2
    assert indirect_interdependencies(g, a) == 6
    assert brute_force(g.graph, a) == (3, 3, 6)


def test_hand_counts_chain_column():
    # three bricks stacked; a 0.5 m gripper means no height-step arcs: chain 3 -> 2 -> 1
    g = AssemblyGraph(wall([(0, 0.0, [G]), (1, 0.0, [G]), (2, 0.0, [G])], length=0.6, gripper=0.5))
    assert set(g.graph.edges) == {(3, 2), (2, 1)}
    a = {1: 1, 2: 1, 3: 2}
    assert (eq10(g, a), direct_interdependencies(g, a), indirect_interdependencies(g, a)) == (2, 1, 1)
    a = {1: 1, 2: 2, 3: 1}  # UAV 1 waits for 2, UAV 2 for 1; (3, 1) is intra
    assert (eq10(g, a), direct_interdependencies(g, a), indirect_interdependencies(g, a)) == (2, 2, 0)
    a = {1: 1, 2: 2, 3: 3}
    assert eq10_terms(g, a) == {1: 0, 2: 1, 3: 2}
    assert indirect_interdependencies(g, a) == 1  # (3, 1)


def test_arc_that_is_also_a_longer_path_counts_as_direct_only():
    g = nx.DiGraph([(3, 2), (2, 1), (3, 1)])
    a = {1: 1, 2: 2, 3: 3}
    assert (eq10(g, a), direct_interdependencies(g, a), indirect_interdependencies(g, a)) == (3, 3, 0)


def test_conn_of_set_is_the_union_of_descendants():
    g = two_rows()
    A = {5, 9}
    assert conn_of_set(g, A) == g.conn_set(A)
    assert conn_of_set(g.graph, []) == set()


def test_counts_match_brute_force_on_random_dags():
    import random

    for seed in range(60):
        rnd = random.Random(seed)
        n_nodes = rnd.randint(1, 25)
        d = nx.gnp_random_graph(n_nodes, rnd.random() * 0.4, directed=True, seed=seed)
        g = nx.DiGraph([(u, v) for u, v in d.edges if u > v])
        g.add_nodes_from(range(n_nodes))
        k = rnd.randint(1, 4)
        a = {b: rnd.randint(1, k) for b in g}
        r = interdependencies(g, a)
        assert (r.eq10, r.direct, r.indirect) == brute_force(g, a), seed


def test_report_balance_uses_expected_task_times():
    g = two_rows()
    p = Partition({b: 1 if b <= 4 else 2 for b in g.graph}, 3)
    r = interdependencies(g, p, MODEL)
    loads = p.loads_s(g.structure, MODEL)
    assert dict(r.loads_s) == pytest.approx(loads)
    assert loads[3] == 0.0
    assert r.imbalance == pytest.approx(max(loads.values()) / (sum(loads.values()) / 3))


# -- the methods ---------------------------------------------------------------------------
def test_registry_and_errors():
    assert METHODS[0] == "metis"
    assert {"metis", "sparse", "layered", "columns"} <= set(METHODS)
    g = two_rows()
    with pytest.raises(PartitionError, match="known: metis, sparse, layered"):
        make_partition("kmeans", g, MODEL, 3)
    with pytest.raises(PartitionError, match=">= 1"):
        make_partition("metis", g, MODEL, 0)
    with pytest.raises(SkymasonError):
        Partition({1: 4}, 3)
    with pytest.raises(ValueError):
        Partition({1: 1}, 2).check_complete([1, 2])
    with pytest.raises(PartitionError, match="no UAV"):
        eq10(g, {1: 1})


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("spec,n", [("icuas2020", 3), ("mbzirc2020", 4), ("gen:segments=2,layers=3,length=3,seed=5", 2)])
def test_every_method_is_complete_and_deterministic(method, spec, n):
    g = AssemblyGraph(load_structure(spec))
    p = make_partition(method, g, MODEL, n, seed=7)
    assert_complete(p, g, n)
    assert p.method == method
    assert make_partition(method, g, MODEL, n, seed=7) == p


@pytest.mark.parametrize("method", METHODS)
def test_one_uav_owns_everything(method):
    g = AssemblyGraph(load_structure("icuas2020"))
    p = make_partition(method, g, MODEL, 1)
    assert set(p.assignment.values()) == {1}
    assert interdependencies(g, p, MODEL).eq10 == 0


@pytest.mark.parametrize("method", METHODS)
def test_more_uavs_than_bricks(method):
    g = two_rows()
    p = make_partition(method, g, MODEL, 12)
    assert_complete(p, g, 12)
    if method == "metis":  # one brick each is the only allocation under the cap
        assert sorted(len(p.bricks_of(u)) for u in p.uavs) == [0, 0, 0] + [1] * 9


def test_bare_digraph_and_disconnected_graphs():
    g = nx.DiGraph([(2, 1), (3, 2), (5, 4), (6, 5)])  # two separate chains
    p = make_partition("metis", g, None, 2)
    assert_complete(p, g, 2)
    assert eq10(g, p) == 0  # one chain per UAV
    with pytest.raises(PartitionError, match="AssemblyGraph"):
        make_partition("columns", g, None, 2)
    assert make_partition("metis", nx.DiGraph(), None, 3).assignment == {}


def test_whole_segments_when_they_balance():
    # three identical separate segments, three UAVs: zero inter-dependencies
    g = AssemblyGraph(generate_wall(segments=3, layers=3, segment_length_m=3.0, seed=4, mix="green:1"))
    p = make_partition("metis", g, MODEL, 3)
    r = interdependencies(g, p, MODEL)
    assert r.eq10 == 0 and r.direct == 0
    assert {len({g.structure.brick(b).segment for b in p.bricks_of(u)}) for u in p.uavs} == {1}


def reports(spec: str, n: int, seed: int = 0) -> dict[str, object]:
    g = AssemblyGraph(load_structure(spec))
    return {m: interdependencies(g, make_partition(m, g, MODEL, n, seed=seed), MODEL) for m in METHODS}


@pytest.mark.parametrize("spec", ["icuas2020", "mbzirc2020", "gen:segments=3,layers=6,length=4,seed=2"])
def test_metis_beats_the_paper_baselines(spec):
    r = reports(spec, 3)
    table = "; ".join(f"{m}: {x.summary()}" for m, x in r.items())
    best = r["metis"]
    assert best.eq10 < r["sparse"].eq10, table
    assert best.eq10 < r["layered"].eq10, table
    assert best.eq10 <= min(x.eq10 for x in r.values()), table
    assert best.imbalance <= 1.16, table  # eps = 0.15 of the mean expected time
    # Fig. 7 case A: sparse has the most direct inter-dependencies
    assert r["sparse"].direct >= max(x.direct for x in r.values()), table


def test_balance_is_by_expected_time_not_count():
    # a wall of long and short bricks: loads in seconds stay within the tolerance
    g = AssemblyGraph(load_structure("gen:segments=4,layers=4,length=5,seed=3,mix=red:3/orange:1"))
    for n in (2, 3, 5):
        p = make_partition("metis", g, MODEL, n, seed=1)
        loads = p.loads_s(g.structure, MODEL)
        mean = sum(loads.values()) / n
        assert max(loads.values()) <= 1.15 * mean + 1e-6, (n, loads)


def test_seed_changes_nothing_but_tie_breaks():
    g = AssemblyGraph(load_structure("icuas2020"))
    a = make_partition("metis", g, MODEL, 3, seed=0)
    b = make_partition("metis", g, MODEL, 3, seed=0)
    assert a == b and hash(a) == hash(b)
    for s in (1, 2):
        r = interdependencies(g, make_partition("metis", g, MODEL, 3, seed=s), MODEL)
        assert r.eq10 < interdependencies(g, make_partition("layered", g, MODEL, 3), MODEL).eq10


# -- properties --------------------------------------------------------------------------
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    segments=st.integers(1, 3), layers=st.integers(1, 4), length=st.sampled_from([0.6, 1.2, 2.1, 3.0]),
    wseed=st.integers(0, 50), n=st.integers(1, 6), method=st.sampled_from(METHODS), seed=st.integers(0, 3),
)
def test_property_partitions_are_complete(segments, layers, length, wseed, n, method, seed):
    g = AssemblyGraph(generate_wall(segments=segments, layers=layers, segment_length_m=length, seed=wseed))
    p = make_partition(method, g, MODEL, n, seed=seed)
    assert_complete(p, g, n)
    r = interdependencies(g, p, MODEL)
    assert r.eq10 >= 0 and r.indirect >= 0
    assert 0 <= r.direct <= g.graph.number_of_edges()
    assert r.eq10 == sum(r.eq10_terms.values())
    if len(g.graph) <= 40:
        assert (r.eq10, r.direct, r.indirect) == brute_force(g.graph, dict(p.assignment))


# -- scale -------------------------------------------------------------------------------
def test_ten_thousand_bricks_ten_uavs():
    g = AssemblyGraph(load_structure("gen:segments=64,layers=20,length=6,seed=1"))
    assert len(g.graph) >= 10_000
    p = make_partition("metis", g, MODEL, 10, seed=0)
    assert_complete(p, g, 10)
    r = interdependencies(g, p, MODEL)
    lay = eq10(g, make_partition("layered", g, MODEL, 10))
    assert r.imbalance <= 1.16, r.summary()
    assert r.eq10 < lay, (r.summary(), lay)


def test_large_connected_wall_local_search_is_bounded():
    # one long segment (no free lunch from packing whole segments)
    g = AssemblyGraph(load_structure("gen:segments=1,layers=12,length=90,seed=2"))
    p = make_partition("metis", g, MODEL, 6, seed=0)
    assert_complete(p, g, 6)
    r = interdependencies(g, p, MODEL)
    assert r.imbalance <= 1.16, r.summary()
    assert r.eq10 < eq10(g, make_partition("layered", g, MODEL, 6)), r.summary()


# -- time budget ---------------------------------------------------------------------------
class TickClock:
    """A clock the test controls: every reading advances it by ``step`` seconds, so a budget
    runs out after a known number of readings, on any machine."""

    def __init__(self, step: float) -> None:
        self.t, self.step, self.readings = 0.0, step, 0

    def __call__(self) -> float:
        self.readings += 1
        self.t += self.step
        return self.t


def test_time_budget_stops_the_search_with_a_complete_balanced_partition():
    g = AssemblyGraph(load_structure("gen:segments=2,layers=8,length=10,seed=3"))
    free = make_partition("metis", g, MODEL, 5, seed=0)
    r_free = interdependencies(g, free, MODEL)
    for budget in (0.0, 5.0, 50.0):
        clock = TickClock(1.0)
        p = make_partition("metis", g, MODEL, 5, seed=0, time_budget_s=budget, clock=clock)
        assert_complete(p, g, 5)
        r = interdependencies(g, p, MODEL)
        assert r.imbalance <= 1.16, (budget, r.summary())  # the balance repair always runs
        assert clock.readings <= budget + 3  # checked at the first reading past the deadline
    # budget 0: the first METIS start repaired to balance, no local search at all
    zero = make_partition("metis", g, MODEL, 5, seed=0, time_budget_s=0.0, clock=TickClock(1.0))
    assert interdependencies(g, zero, MODEL).eq10 > r_free.eq10


def test_a_budget_that_never_runs_out_gives_the_unbudgeted_partition():
    g = AssemblyGraph(load_structure("gen:segments=3,layers=6,length=8,seed=4"))
    for n in (2, 4, 9):
        free = make_partition("metis", g, MODEL, n, seed=1)
        clock = TickClock(0.0)  # time never moves
        timed = make_partition("metis", g, MODEL, n, seed=1, time_budget_s=1.0, clock=clock)
        assert timed.assignment == free.assignment
        assert clock.readings > 10  # it kept looking at the clock while it searched


def test_same_clock_readings_same_partition():
    g = AssemblyGraph(load_structure("gen:segments=2,layers=8,length=10,seed=3"))
    a = make_partition("metis", g, MODEL, 4, seed=0, time_budget_s=300.0, clock=TickClock(1.0))
    b = make_partition("metis", g, MODEL, 4, seed=0, time_budget_s=300.0, clock=TickClock(1.0))
    assert a.assignment == b.assignment


def test_time_budget_refusals():
    g = AssemblyGraph(load_structure("icuas2020"))
    with pytest.raises(PartitionError, match="needs the clock"):
        make_partition("metis", g, MODEL, 3, time_budget_s=1.0)
    for bad in (-1.0, float("nan"), "1", True):
        with pytest.raises(PartitionError, match="time budget must be a number of seconds >= 0"):
            make_partition("metis", g, MODEL, 3, time_budget_s=bad, clock=TickClock(1.0))  # type: ignore[arg-type]
    # the other methods take no measurable time: a budget is accepted and changes nothing
    for method in ("sparse", "layered", "columns"):
        assert make_partition(method, g, MODEL, 3, time_budget_s=0.0, clock=TickClock(1.0)).assignment == \
            make_partition(method, g, MODEL, 3).assignment


def test_a_mission_flies_the_budgeted_partition():
    from skymason.mission.config import MissionConfig
    from skymason.mission.runner import prepare, simulate

    spec = "gen:segments=2,layers=8,length=10,seed=3"
    cfg = MissionConfig(structure=spec, uavs=5, strategy="decentralized", fail_prob=0.0, partition_budget_s=0.0,
                        watch_separation=False)
    prep = prepare(cfg)
    assert prep.partition("metis", 5, budget_s=0.0).assignment != prep.partition("metis", 5).assignment
    r = simulate(cfg)
    assert r.complete
    assert prep._partitions.keys() >= {("metis", 5, 0, prep.model, 0.0)}

import networkx as nx
import pytest
from hypothesis import given, settings, strategies as st

from planner.assembly_graph import AssemblyGraph
from planner.durations import DurationModel
from planner.library import generate_wall, icuas2020
from tests.helpers import G, R, wall


def edges_of(g: AssemblyGraph, constraint: int) -> set[tuple[int, int]]:
    return {(u, v) for u, v, c in g.graph.edges(data="constraint") if constraint in c}


def test_constraint1_support_edges():
    # layer 0: [G G G G] = 1..4; layer 1 staggered: [R G G G R] = 5..9
    g = AssemblyGraph(wall([(0, 0.0, [G, G, G, G]), (1, 0.0, [R, G, G, G, R])]))
    assert edges_of(g, 1) == {(5, 1), (6, 1), (6, 2), (7, 2), (7, 3), (8, 3), (8, 4), (9, 4)}


def test_constraint2_rows_grow_from_the_central_brick():
    # five bricks: the centre of the row (1.2 m) is inside brick 3
    g = AssemblyGraph(wall([(0, 0.0, [R, G, G, G, R])]))
    assert edges_of(g, 2) == {(1, 2), (2, 3), (4, 3), (5, 4)}
    assert g.deps[3] == ()
    # even row: the midpoint is a joint, the brick on the origin side is central
    g = AssemblyGraph(wall([(0, 0.0, [G, G, G, G])]))
    assert edges_of(g, 2) == {(1, 2), (3, 2), (4, 3)}


def test_constraint2_gap_splits_a_row_into_runs():
    g = AssemblyGraph(wall([(0, 0.0, [G, G]), (0, 1.5, [R, G, R])], length=3.0))
    # run 1: bricks 1,2 (joint at 0.6: brick 1 central); run 2: bricks 3,4,5 (brick 4 central)
    assert edges_of(g, 2) == {(2, 1), (3, 4), (5, 4)}


def test_constraint3_gripper_steps():
    rows = [(0, 0.0, [G, G, G, G]), (1, 0.0, [G, G, G, G]), (2, 0.0, [G, G, G, G])]
    # gripper 0.3 m, bricks 0.2 m: a step of 2 layers (0.4 m) is too deep -> k = 2
    g = AssemblyGraph(wall(rows, gripper=0.3))
    assert g.height_step_layers == 2
    c3 = edges_of(g, 3)
    # brick 10 (layer 2, 0.6-1.2) touches bricks 1, 2, 3 of layer 0
    assert {(10, 1), (10, 2), (10, 3)} <= c3
    assert (10, 4) not in c3
    assert all(g.structure.brick(u).layer - g.structure.brick(v).layer == 2 for u, v in c3)
    # a long gripper allows 2-layer steps: no constraint-3 edge at all here
    assert edges_of(AssemblyGraph(wall(rows, gripper=0.5)), 3) == set()


def test_fig2_allowed_and_forbidden_cases():
    # layer 0: [G G G G] 1..4 (2 central); layer 1: [G G G] 5..7 over 0-1.8 (6 central);
    # layer 2: one brick 8 over 1.2-1.8
    s = wall([(0, 0.0, [G, G, G, G]), (1, 0.0, [G, G, G]), (2, 1.2, [G])])
    g = AssemblyGraph(s)
    v = g.violated_constraints
    assert v(2, set()) == set()                 # A: the central brick of an empty row
    assert v(3, {2}) == set()                   # D: next to a placed brick, toward the centre
    assert v(6, set()) == {1}                   # B: central brick of its row, support missing
    assert v(5, {2}) == {1, 2}                  # C: floating, and its row is empty
    assert v(4, {2}) == {2}                     # E: would leave a hole next to the centre
    assert v(8, {1, 2, 3, 5, 6, 7}) == {3}      # F: brick 4 could never be placed after it
    assert g.is_feasible(8, {1, 2, 3, 4, 5, 6, 7})


def test_feasible_set_eq2_and_topological_order():
    g = AssemblyGraph(icuas2020())
    assert g.feasible(set()) == {b for b, d in g.deps.items() if not d}
    order = g.topological_order()
    assert sorted(order) == sorted(g.deps) and g.is_order_valid(order)
    assert not g.is_order_valid(list(reversed(order)))
    assert [b for gen in g.layers() for b in gen] and g.is_order_valid([b for gen in g.layers() for b in gen])


def test_conn_eq8_eq9():
    g = AssemblyGraph(wall([(0, 0.0, [G, G, G, G]), (1, 0.0, [R, G, G, G, R])]))
    # brick 5 (layer 1, left end) depends on 6 (c2) and 1 (support); 6 on 7, 1, 2; ...
    assert g.conn(5) == nx.descendants(g.graph, 5)
    assert {1, 6, 7, 2} <= g.conn(5)
    assert g.conn(2) == set()
    assert g.conn_set([1, 5]) == g.conn(1) | g.conn(5)


def test_critical_path_and_lower_bound():
    s = wall([(0, 0.0, [G, G, G, G]), (1, 0.0, [G, G, G, G])])
    g = AssemblyGraph(s)
    m = DurationModel()
    chain, length = g.critical_path(m)
    assert len(chain) >= 3
    assert all(g.graph.has_edge(later, earlier) for earlier, later in zip(chain, chain[1:]))
    first = s.brick(chain[0])
    assert length == pytest.approx(m.task_s(s, first) + (len(chain) - 1) * m.expected_place_s)
    work = g.total_work_s(m)
    assert g.lower_bound_s(m, 1) == pytest.approx(max(length, work))
    assert g.lower_bound_s(m, 100) == pytest.approx(max(length, work / 100))


def test_json_export_shape():
    j = AssemblyGraph(icuas2020()).to_json()
    assert len(j["bricks"]) == 26
    b = j["bricks"][0]
    assert {"id", "type", "segment", "layer", "start_m", "end_m", "height_m"} <= set(b)
    assert all(len(e) == 2 for e in j["edges"])


@settings(max_examples=40, deadline=None)
@given(segments=st.integers(1, 3), layers=st.integers(1, 5), length=st.sampled_from([1.8, 2.4, 4.0, 6.0]),
       seed=st.integers(0, 10_000), gripper=st.sampled_from([0.15, 0.3, 0.5]))
def test_property_generated_walls_are_acyclic(segments, layers, length, seed, gripper):
    w = generate_wall(segments=segments, layers=layers, segment_length_m=length, seed=seed)
    from dataclasses import replace
    w = replace(w, gripper_length_m=gripper)
    g = AssemblyGraph(w)
    assert nx.is_directed_acyclic_graph(g.graph)
    assert g.is_order_valid(g.topological_order())
    # every brick above layer 0 has a support edge
    assert all(any(1 in g.graph.edges[b.id, d]["constraint"] for d in g.deps[b.id]) for b in w.bricks if b.layer)

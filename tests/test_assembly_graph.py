import math

import networkx as nx
import pytest
from hypothesis import given, settings, strategies as st

from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.durations import DurationModel
from skymason.planner.errors import StructureError
from skymason.planner.geometry import Ned
from skymason.planner.library import generate_wall, icuas2020
from skymason.planner.structure import Segment, Structure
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
    assert len(j["bricks"]) == 23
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


# -- rows across segments: corners and interlocking -----------------------------------------------

EAST, NORTH = math.pi / 2, 0.0


def corner_wall(bricks, *, seg2_origin=(0.1, 1.7), seg2_length=1.2, across=True, gripper=0.3):
    """An L: segment 1 runs 1.8 m east from the origin, segment 2 north from ``seg2_origin``."""
    segs = [Segment(1, Ned(0.0, 0.0, 0.0), EAST, 1.8), Segment(2, Ned(*seg2_origin, 0.0), NORTH, seg2_length)]
    return Structure.build("corner", segs, bricks, stock=Ned(-8.0, 1.0, 0.0), rows_across_segments=across,
                           gripper_length_m=gripper)


def test_a_row_runs_round_a_butt_corner():
    # segment 1: [G G G] = 1, 2, 3 (0-1.8 m); segment 2 starts against brick 3's side: [G G] = 4, 5
    w = corner_wall([(1, G, 1, 0, 0.0), (2, G, 1, 0, 0.6), (3, G, 1, 0, 1.2), (4, G, 2, 0, 0.0), (5, G, 2, 0, 0.6)])
    assert w.contacts.beside == [(3, 4)]
    g = AssemblyGraph(w)
    # one row of 3.0 m: its midpoint (1.5 m) is inside brick 3, the corner brick
    assert edges_of(g, 2) == {(1, 2), (2, 3), (4, 3), (5, 4)}
    assert g.deps[3] == ()
    assert nx.number_weakly_connected_components(g.graph) == 1
    # the same L as two walls of their own (skymason 0.1): two rows, two components
    g0 = AssemblyGraph(corner_wall([(1, G, 1, 0, 0.0), (2, G, 1, 0, 0.6), (3, G, 1, 0, 1.2), (4, G, 2, 0, 0.0),
                                    (5, G, 2, 0, 0.6)], across=False))
    assert edges_of(g0, 2) == {(1, 2), (3, 2), (5, 4)}
    assert nx.number_weakly_connected_components(g0.graph) == 2


def test_central_brick_on_the_joint_is_the_one_nearer_the_row_start():
    # [G G] + [G G]: the midpoint (1.2 m along the row) is the joint between 2 and 3
    segs = [Segment(1, Ned(0.0, 0.0, 0.0), EAST, 1.2), Segment(2, Ned(0.1, 1.1, 0.0), NORTH, 1.2)]
    w = Structure.build("c", segs, [(1, G, 1, 0, 0.0), (2, G, 1, 0, 0.6), (3, G, 2, 0, 0.0), (4, G, 2, 0, 0.6)],
                        stock=Ned(-8, 0, 0))
    assert edges_of(AssemblyGraph(w), 2) == {(1, 2), (3, 2), (4, 3)}


def interlocked(across=True):
    # segment 2 starts at the outer corner, so both legs can hold the 0.2 x 0.2 m corner square.
    # layer 0: segment 1 owns the corner: [G G G] 1-3 (0-1.8 m); segment 2 from 0.2 m: [G G] 4, 5
    # layer 1: segment 2 owns it: [G G] 6, 7 (0-1.2 m); segment 1 stops short of it: [R G G] 8-10 (0.1-1.6 m)
    return corner_wall([(1, G, 1, 0, 0.0), (2, G, 1, 0, 0.6), (3, G, 1, 0, 1.2), (4, G, 2, 0, 0.2), (5, G, 2, 0, 0.8),
                        (6, G, 2, 1, 0.0), (7, G, 2, 1, 0.6), (8, R, 1, 1, 0.1), (9, G, 1, 1, 0.4), (10, G, 1, 1, 1.0)],
                       seg2_origin=(-0.1, 1.7), seg2_length=1.4, across=across)


def test_an_interlocking_corner_brick_rests_on_both_legs():
    w = interlocked()
    assert [lower for lower, _ in w.contacts.rests_on[6]] == [3]
    [(lower, (lo, hi))] = w.contacts.rests_on[6]
    assert (lo, hi) == (pytest.approx(0.0, abs=1e-5), pytest.approx(0.2, abs=1e-5))  # the corner square
    g = AssemblyGraph(w)
    assert {d for d in g.deps[6] if 1 in g.graph.edges[6, d]["constraint"]} == {3, 4}
    # both layers are one row round the corner: 3|4 touch in layer 0, 10|6 in layer 1
    assert w.contacts.beside == [(3, 4), (6, 10)]
    c2 = edges_of(g, 2)
    # layer 0: 3.0 m, midpoint 1.5 m inside brick 3; layer 1: 1.5 + 1.2 = 2.7 m, midpoint 1.35 m in brick 10
    assert {(2, 3), (1, 2), (4, 3), (5, 4)} <= c2
    assert {(9, 10), (8, 9), (6, 10), (7, 6)} <= c2
    assert nx.is_directed_acyclic_graph(g.graph) and nx.number_weakly_connected_components(g.graph) == 1


def test_an_interlocking_corner_without_rows_across_segments_is_unsupported():
    with pytest.raises(StructureError, match=r"brick 6: is not fully supported") as e:
        interlocked(across=False)
    assert e.value.rule == "unsupported"


def test_a_corner_brick_over_a_hole_is_unsupported():
    # layer 1 of segment 2 covers the corner square, but nothing is below it in layer 0
    with pytest.raises(StructureError, match="brick 6") as e:
        corner_wall([(1, G, 1, 0, 0.0), (2, G, 1, 0, 0.6), (4, G, 2, 0, 0.2), (5, G, 2, 0, 0.8), (6, G, 2, 1, 0.0)],
                    seg2_origin=(-0.1, 1.7), seg2_length=1.4)
    assert e.value.rule == "unsupported"


def test_bricks_of_two_legs_sharing_the_corner_overlap():
    with pytest.raises(StructureError, match="overlaps brick 3 of segment 1") as e:
        corner_wall([(1, G, 1, 0, 0.0), (2, G, 1, 0, 0.6), (3, G, 1, 0, 1.2), (4, G, 2, 0, 0.0)],
                    seg2_origin=(-0.1, 1.7), seg2_length=1.4)
    assert e.value.rule == "overlap"


def test_gripper_step_applies_across_the_corner():
    # butt corner, three layers of [G G G] + [G G]; with k = 2, layer 2 of one leg must wait for
    # the touching bricks of layer 0 of the other leg
    bricks, bid = [], 1
    for layer in range(3):
        for seg, n in ((1, 3), (2, 2)):
            for i in range(n):
                bricks.append((bid, G, seg, layer, 0.6 * i))
                bid += 1
    w = corner_wall(bricks)
    g = AssemblyGraph(w)
    assert g.height_step_layers == 2
    c3 = edges_of(g, 3)
    by = {(b.segment, b.layer, round(b.start_m, 1)): b.id for b in w.bricks}
    # the first brick of leg 2 in layer 2 touches the corner brick of leg 1 in layer 0 (and vice versa)
    assert (by[(2, 2, 0.0)], by[(1, 0, 1.2)]) in c3
    assert (by[(1, 2, 1.2)], by[(2, 0, 0.0)]) in c3
    assert all(w.brick(u).layer - w.brick(v).layer == 2 for u, v in c3)


def test_a_straight_joint_between_two_segments_is_one_row():
    # two collinear segments end to end: [G G] + [G G G], one row of 3.0 m, centre in brick 3
    segs = [Segment(1, Ned(0.0, 0.0, 0.0), EAST, 1.2), Segment(2, Ned(0.0, 1.2, 0.0), EAST, 1.8)]
    w = Structure.build("joint", segs, [(1, G, 1, 0, 0.0), (2, G, 1, 0, 0.6), (3, G, 2, 0, 0.0), (4, G, 2, 0, 0.6),
                                        (5, G, 2, 0, 1.2)], stock=Ned(-8, 1.5, 0))
    assert w.contacts.beside == [(2, 3)]
    assert edges_of(AssemblyGraph(w), 2) == {(1, 2), (2, 3), (4, 3), (5, 4)}


def test_a_closed_ring_grows_from_one_centre_without_a_cycle():
    # a square ring of four 1.2 m legs (butt corners all round): the row has no ends
    segs = [Segment(1, Ned(0.0, 0.0, 0.0), EAST, 1.2), Segment(2, Ned(0.1, 1.1, 0.0), NORTH, 1.2),
            Segment(3, Ned(1.4, 1.2, 0.0), -EAST, 1.2), Segment(4, Ned(1.3, 0.1, 0.0), math.pi, 1.2)]
    bricks = [(i + 1, G, 1 + i // 2, 0, 0.6 * (i % 2)) for i in range(8)]
    w = Structure.build("ring", segs, bricks, stock=Ned(-8, 0.6, 0))
    assert len(w.contacts.beside) == 4
    g = AssemblyGraph(w)
    c2 = edges_of(g, 2)
    assert len(c2) == 7 and nx.is_directed_acyclic_graph(g.graph)
    assert len([b for b in g.deps if not g.deps[b]]) == 1  # one central brick

import math
from collections import Counter

import pytest

from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.errors import StructureError
from skymason.planner.library import generate_wall, icuas2020, load_structure, mbzirc2020
from skymason.planner.structure import BrickType
from skymason.planner.structure_file import read_structure_file, structure_to_dict

import networkx as nx
import yaml


def test_icuas2020_is_an_l_whose_every_layer_is_one_row_round_the_corner():
    w = icuas2020()
    g = AssemblyGraph(w)
    assert len(w) == 23 and {b.layer for b in w.bricks} == {0, 1, 2}
    h1, h2 = (s.heading_rad for s in w.segments)
    assert math.isclose(abs(h1 - h2), math.pi / 2)  # a geometric L
    assert {b.type for b in w.bricks} == {BrickType.RED, BrickType.GREEN, BrickType.BLUE, BrickType.ORANGE}
    # section V: "the graph of the considered wall is connected"
    assert nx.number_weakly_connected_components(g.graph) == 1
    # each layer: the two legs' rows touch at the corner, one row, one central brick
    assert len(w.contacts.beside) == 3
    for layer in (0, 1, 2):
        row = [b.id for b in w.bricks if b.layer == layer]
        c2 = {(u, v) for u, v in g.graph.edges if u in row and 2 in g.graph.edges[u, v]["constraint"]}
        assert len(c2) == len(row) - 1
        assert len([b for b in row if not any(u == b for u, _ in c2)]) == 1
    # the reference point of h1/h2 lies on the wall (half-way along it, on leg 1)
    m = w.base_middle
    assert math.isclose(m.north_m, 0.0, abs_tol=1e-9) and 0.0 < m.east_m < w.segments[0].length_m
    # the legs' outer faces are flush at the corner (a butt corner)
    s1_end = w.segments[0].point_at(w.segments[0].length_m)
    assert math.isclose(w.segments[1].origin.north_m, s1_end.north_m + 0.1)
    assert math.isclose(w.segments[1].origin.east_m + 0.1, s1_end.east_m)


def test_icuas2020_split_is_the_old_wall_in_two_components():
    w = load_structure("icuas2020-split")
    g = AssemblyGraph(w)
    assert len(w) == 26 and not w.rows_across_segments
    assert nx.number_weakly_connected_components(g.graph) == 2
    assert {frozenset(c) for c in nx.weakly_connected_components(g.graph)} == {
        frozenset(range(1, 14)), frozenset(range(14, 27))}


def test_mbzirc2020_matches_the_challenge():
    w = mbzirc2020()
    assert len(w) == 46
    assert [s.length_m for s in w.segments] == [4.0] * 4
    assert all(math.isclose(s.origin.down_m, -1.7) for s in w.segments)
    headings = [s.heading_rad for s in w.segments]
    assert headings[0] != headings[1] and headings[0] == headings[2]  # zig-zag
    for seg in (1, 2, 3):
        for layer in (0, 1):
            row = [b for b in w.bricks if b.segment == seg and b.layer == layer]
            assert Counter(b.type for b in row) == {BrickType.RED: 4, BrickType.GREEN: 2, BrickType.BLUE: 1}
            assert math.isclose(sum(b.length_m for b in row), 3.6)
    for layer in (0, 1):
        row = [b for b in w.bricks if b.segment == 4 and b.layer == layer]
        assert [b.type for b in row] == [BrickType.ORANGE, BrickType.ORANGE]
    # bricks stand on the 1.7 m supports
    assert all(math.isclose(b.pose.down_m, -1.7 - (b.layer + 0.5) * 0.2) for b in w.bricks)


def test_generator_is_deterministic_and_scales():
    a = generate_wall(segments=3, layers=4, seed=7)
    b = generate_wall(segments=3, layers=4, seed=7)
    assert [(x.type, x.start_m) for x in a.bricks] == [(x.type, x.start_m) for x in b.bricks]
    big = load_structure("gen:segments=60,layers=25,length=6,seed=1")
    assert len(big) >= 10_000
    g = AssemblyGraph(big)
    assert g.graph.number_of_nodes() == len(big)


def test_generator_mix():
    w = load_structure("gen:segments=2,layers=2,length=3.6,mix=red:1/blue:1,seed=3")
    assert {b.type for b in w.bricks} <= {BrickType.RED, BrickType.BLUE}


def test_brick_pose_is_local_ned():
    w = icuas2020()
    b = w.bricks[0]  # segment 1 runs east from the origin
    assert math.isclose(b.pose.north_m, 0.0, abs_tol=1e-9)
    assert math.isclose(b.pose.east_m, b.centre_m)
    assert math.isclose(b.pose.down_m, -0.1)


def test_file_round_trip_yaml_and_toml(tmp_path):
    w = icuas2020()
    d = structure_to_dict(w)
    y = tmp_path / "wall.yaml"
    y.write_text(yaml.safe_dump(d))
    w2 = read_structure_file(y)
    assert [(b.id, b.type, b.segment, b.layer, b.start_m) for b in w2.bricks] == [
        (b.id, b.type, b.segment, b.layer, b.start_m) for b in w.bricks]
    t = tmp_path / "wall.toml"
    t.write_text("""
name = "small"
stock = [-5.0, 1.2, 0.0]
[[segments]]
id = 1
origin = [0.0, 0.0, 0.0]
heading_deg = 90
length_m = 2.4
[[rows]]
segment = 1
layer = 0
types = ["green", "green", "green", "green"]
[[rows]]
segment = 1
layer = 1
types = ["red", "green", "green", "green", "red"]
""")
    w3 = load_structure(str(t))
    assert w3.name == "small" and len(w3) == 9


def test_files_say_whether_rows_cross_segments(tmp_path):
    """An interlocking corner in a file; the same file with rows_across_segments: false (each
    leg a wall of its own) is refused, since the corner brick would float; the key round-trips."""
    text = """
stock: [-8.0, 1.0, 0.0]
segments:
  - {id: 1, origin: [0, 0, 0], heading_deg: 90, length_m: 1.8}
  - {id: 2, origin: [-0.1, 1.7, 0], heading_deg: 0, length_m: 1.4}
rows:
  - {segment: 1, layer: 0, start_m: 0.0, types: [green, green, green]}
  - {segment: 2, layer: 0, start_m: 0.2, types: [green, green]}
  - {segment: 2, layer: 1, start_m: 0.0, types: [green, green]}
  - {segment: 1, layer: 1, start_m: 0.1, types: [red, green, green]}
"""
    f = tmp_path / "corner.yaml"
    f.write_text(text)
    w = read_structure_file(f)
    assert w.rows_across_segments and nx.number_weakly_connected_components(AssemblyGraph(w).graph) == 1
    assert structure_to_dict(w)["rows_across_segments"] is True
    f.write_text(text + "rows_across_segments: false\n")
    with pytest.raises(StructureError, match="brick 6: is not fully supported") as e:
        read_structure_file(f)
    assert e.value.rule == "unsupported"
    f.write_text(text + "rows_across_segments: maybe\n")
    with pytest.raises(StructureError, match="rows_across_segments must be true or false"):
        read_structure_file(f)
    split = structure_to_dict(load_structure("icuas2020-split"))
    y = tmp_path / "split.yaml"
    y.write_text(yaml.safe_dump(split))
    assert not read_structure_file(y).rows_across_segments


BASE = """
stock: [-5.0, 1.2, 0.0]
segments:
  - {id: 1, origin: [0, 0, 0], heading_deg: 90, length_m: 2.4}
"""


@pytest.mark.parametrize("body, rule, brick", [
    ("bricks:\n  - {id: 1, type: green, segment: 1, layer: 0, start_m: 0.0}\n  - {id: 2, type: green, segment: 1, layer: 0, start_m: 0.3}\n", "overlap", 2),
    ("bricks:\n  - {id: 1, type: green, segment: 1, layer: 0, start_m: 0.0}\n  - {id: 2, type: blue, segment: 1, layer: 1, start_m: 0.0}\n", "unsupported", 2),
    ("bricks:\n  - {id: 7, type: blue, segment: 1, layer: 0, start_m: 1.8}\n", "outside-segment", 7),
    ("bricks:\n  - {id: 3, type: purple, segment: 1, layer: 0, start_m: 0.0}\n", "unknown-type", 3),
    ("bricks:\n  - {id: 4, type: red, segment: 1, layer: 0, start_m: 0.0}\n  - {id: 4, type: red, segment: 1, layer: 0, start_m: 0.3}\n", "duplicate-id", 4),
    ("bricks:\n  - {id: 1, type: green, segment: 1, layer: 0, start_m: 0.0}\n  - {id: 2, type: green, segment: 1, layer: 0, start_m: 0.6}\ndependencies:\n  - [1, 2]\n  - [2, 1]\n", "cycle", None),
])
def test_bad_files_name_brick_and_rule(tmp_path, body, rule, brick):
    f = tmp_path / "bad.yaml"
    f.write_text(BASE + body)
    with pytest.raises(StructureError) as e:
        load_structure(str(f))
    assert e.value.rule == rule
    if brick is not None:
        assert e.value.brick == brick
        assert f"brick {brick}" in str(e.value)
    assert str(f) in str(e.value) and rule in str(e.value)


def test_unknown_structure_and_bad_generator():
    with pytest.raises(StructureError, match="unknown structure"):
        load_structure("nope")
    with pytest.raises(StructureError, match="unknown generator option"):
        load_structure("gen:segmentz=3")


@pytest.mark.parametrize("text, rule, match", [
    ("stock: [0, 0, 0]\nsegments:\n  - {id: 1, origin: [0, 0, 0], heading_deg: 90, length_m: 2.4}\n", "format", "at least one brick"),
    ("stock: [0, 0, 0]\nsegments:\n  - {id: 1, origin: [0, 0, 0], heading_deg: 90, length_m: .inf}\nrows:\n  - {segment: 1, layer: 0, types: [red]}\n", "format", "non-finite"),
    ("stock: [0, 0, 0]\nsegments:\n  - {id: 1, origin: [0, 0, 0], heading_deg: 90, length_m: 2.4}\nbricks:\n  - {id: 1, type: red, segment: 1, layer: 0, start_m: .nan}\n", "format", "finite"),
    ("stock: [0, 0, 0]\nsegments:\n  - {id: 1, origin: [0, 0, 0], heading_deg: 90, length_m: 2.4}\nrows:\n  - {segment: 1, layer: 0, types: red}\n", "format", "must be a list"),
    ("stock: [0, 0, 0]\ngripper_length_m: abc\nsegments:\n  - {id: 1, origin: [0, 0, 0], heading_deg: 90, length_m: 2.4}\nrows:\n  - {segment: 1, layer: 0, types: [red]}\n", "format", "gripper_length_m"),
    # two segments crossing at the same height: an L whose second leg starts inside the first
    ("stock: [0, 0, 0]\nsegments:\n  - {id: 1, origin: [0, 0, 0], heading_deg: 90, length_m: 2.4}\n  - {id: 2, origin: [-1.0, 1.2, 0], heading_deg: 0, length_m: 2.4}\nrows:\n  - {segment: 1, layer: 0, types: [green, green, green, green]}\n  - {segment: 2, layer: 0, types: [green, green, green, green]}\n", "overlap", "segment 1"),
])
def test_more_bad_files(tmp_path, text, rule, match):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(StructureError, match=match) as e:
        load_structure(str(f))
    assert e.value.rule == rule

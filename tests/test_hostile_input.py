"""Bad input gets one line, exit 2, in bounded time and memory (planner/limits.py).

Every reproduced report has its test (a one-line refusal naming the file, brick or option);
then property-based fuzzing of structure files and of the ``run``/``graph``/``partition``/
``mock-autopilot`` command lines (parsing and validation only: no mission is flown).
"""

from __future__ import annotations

import importlib
import contextlib
import io
import json
import subprocess
import sys
import time

import pytest
import yaml
import os

from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import skymason.mission.drawing
import skymason.mission.mavlink_backend
import skymason.mission.runner
import skymason.mock_autopilot.cli as mock_cli
from skymason.mission.cli import main
from skymason.mission.config import ConfigError, MissionConfig, parse_crash, parse_outage
from skymason.planner import limits
from skymason.planner.errors import SkymasonError, StructureError
from skymason.planner.library import load_structure
from skymason.planner.structure import Structure
import skymason.planner.structure_file
from skymason.planner.structure_file import parse_structure_text, read_structure_file, structure_from_dict

GOOD = """name: w
stock: [-8.0, 1.8, 0.0]
segments:
  - {id: 1, origin: [0, 0, 0], heading_deg: 90, length_m: 3.6}
rows:
  - {segment: 1, layer: 0, start_m: 0.0, types: [green, blue, blue, green]}
bricks:
  - {id: 100, type: red, segment: 1, layer: 1, start_m: 0.0}
dependencies:
  - [100, 2]
"""


def one_line(capsys, argv, *needles) -> str:
    """Run ``skymason ARGV`` in-process: exit 2, exactly one line on stderr naming ``needles``."""
    try:
        rc = main(argv)
    except SystemExit as exc:  # argparse's own usage errors
        rc = exc.code
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert rc == 2, (argv, err)
    assert len(lines) == 1 and lines[0].startswith("skymason: error: "), err
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def bad_file(capsys, tmp_path, text: str | bytes, *needles, suffix=".yaml", command=("graph", "--json")) -> str:
    f = tmp_path / f"wall{suffix}"
    f.write_bytes(text if isinstance(text, bytes) else text.encode())
    t = time.monotonic()
    line = one_line(capsys, [*command, "--structure", str(f)], str(f), *needles)
    assert time.monotonic() - t < 10
    return line


# -- the reports: structure files ----------------------------------------------------------------
def test_good_file_in_yaml_json_and_toml_still_loads(tmp_path):
    data = yaml.safe_load(GOOD)
    (tmp_path / "w.yaml").write_text(GOOD)
    (tmp_path / "w.json").write_text(json.dumps(data))
    (tmp_path / "w.toml").write_text('stock = [-8.0, 1.8, 0.0]\n[[segments]]\nid = 1\norigin = [0, 0, 0]\n'
                                     'heading_deg = 90\nlength_m = 3.6\n[[rows]]\nsegment = 1\nlayer = 0\n'
                                     'types = ["green", "blue", "blue", "green"]\n')
    assert len(read_structure_file(tmp_path / "w.yaml")) == len(read_structure_file(tmp_path / "w.json")) == 5
    assert len(read_structure_file(tmp_path / "w.toml")) == 4
    # a few aliases are fine (and 36e-1 is a number, as in YAML 1.2)
    aliased = GOOD.replace("origin: [0, 0, 0]", "origin: &o [0, 0, 0], safe_point: *o").replace("3.6}", "36e-1}")
    s = structure_from_dict(parse_structure_text(aliased))
    assert len(s) == 5 and s.segments[0].length_m == 3.6 and s.safe_points[1].north_m == 0.0


def test_binary_file(capsys, tmp_path):
    bad_file(capsys, tmp_path, b"\xff\xfe\x00\x01binary", "not UTF-8", "offset 0")


def test_deep_nesting(capsys, tmp_path):
    bad_file(capsys, tmp_path, "stock: " + "[" * 100_000 + "]" * 100_000 + "\n", "nest")
    bad_file(capsys, tmp_path, "stock: " + "[" * 40 + "]" * 40 + "\n", "nest more than 32 deep")
    bad_file(capsys, tmp_path, '{"stock": ' + "[" * 100_000 + "]" * 100_000 + "}", "nest", suffix=".json")
    bad_file(capsys, tmp_path, "stock = " + "[" * 100_000 + "]" * 100_000 + "\n", "nest", suffix=".toml")


@pytest.mark.parametrize("old, new, needles", [
    ("id: 100", "id: .inf", ("brick #1 id must be a whole number",)),
    ("layer: 1", "layer: .inf", ("brick 100: layer must be a whole number 0..999",)),
    ("[100, 2]", "[.inf, 2]", ("dependency [inf, 2]",)),
    ("name: w", "name: w\ngripper_length_m: 1e308", ("gripper_length_m is out of range", "<= 10 m")),
    ("name: w", "name: w\ngripper_length_m: .inf", ("gripper_length_m is non-finite",)),
    ("bricks:\n  - {id: 100, type: red, segment: 1, layer: 1, start_m: 0.0}", "bricks: 5", ("bricks must be a list",)),
    ("segments:\n  - {id: 1, origin: [0, 0, 0], heading_deg: 90, length_m: 3.6}", "segments: true",
     ("segments must be a list",)),
    ("id: 100", "id: true", ("brick #1 id must be a whole number", "got True")),
    ("stock: [-8.0, 1.8, 0.0]", "stock: [1e308, 0, 0]", ("stock north_m is out of range", "100,000 m")),
    ("origin: [0, 0, 0]", "origin: [1e308, 0, 0]", ("segment 1 origin north_m is out of range",)),
    ("name: w", "name: w\norigin: [47.4, 8.5, 1e308]", ("origin altitude is out of range",)),
    ("name: w", "name: " + "n" * 300, ("name has 300 characters; at most 200",)),
    ("name: w", 'name: "a\\nb"', ("name must be printable text",)),
    ("heading_deg: 90", "heading_deg: 90, colour: red", ("unknown key(s) ['colour']",)),
])
def test_bad_values_are_named(capsys, tmp_path, old, new, needles):
    assert old in GOOD
    bad_file(capsys, tmp_path, GOOD.replace(old, new), *needles)


def test_float_ids_are_refused_not_truncated(capsys, tmp_path):
    two = GOOD.replace("id: 100", "id: 100.2") + "  - {id: 100.7, type: red, segment: 1, layer: 1, start_m: 0.3}\n"
    two = two.replace("dependencies:\n  - [100, 2]\n", "")
    bad_file(capsys, tmp_path, two, "brick #1 id must be a whole number", "got 100.2")
    f = tmp_path / "ok.yaml"  # 100.0 is a whole number
    f.write_text(GOOD.replace("id: 100", "id: 100.0"))
    assert 100 in {b.id for b in read_structure_file(f).bricks}


def test_duplicate_keys(capsys, tmp_path):
    bad_file(capsys, tmp_path, GOOD + "name: again\n", "duplicate key 'name'", "line 11")
    bad_file(capsys, tmp_path, GOOD.replace("{id: 100,", "{id: 100, id: 101,"), "duplicate key 'id'")
    bad_file(capsys, tmp_path, '{"stock": [0, 0, 0], "stock": [1, 1, 1]}', "duplicate key 'stock'", suffix=".json")


def test_billion_laughs(capsys, tmp_path):
    lines = ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for prev, name in zip("abcdefgh", "bcdefghi"):
        lines.append(f"{name}: &{name} [{','.join(['*' + prev] * 9)}]")
    bad_file(capsys, tmp_path, "\n".join(lines) + "\n", "more than 3,000,000 values", "aliases count again")
    many = "a: &a 1\nb: [" + ", ".join(["*a"] * 101) + "]\n"
    bad_file(capsys, tmp_path, many, "more than 100 YAML aliases")
    bad_file(capsys, tmp_path, "a: &a [*a]\n", "recursive alias")


@pytest.mark.parametrize("key", ["stock", "origin"])
def test_far_stock_or_origin_is_refused_before_a_run(capsys, tmp_path, key):
    old = "stock: [-8.0, 1.8, 0.0]" if key == "stock" else "origin: [0, 0, 0]"
    new = old.replace("-8.0" if key == "stock" else "[0", "1e308" if key == "stock" else "[1e308")
    bad_file(capsys, tmp_path, GOOD.replace(old, new), "out of range", command=("run", "--json"))


def test_huge_file_is_refused_before_it_is_read(tmp_path, monkeypatch):
    f = tmp_path / "huge.yaml"
    with open(f, "wb") as fh:  # 100 MB, sparse: refused on its size, never opened
        fh.truncate(100 * 2**20)
    read = []
    monkeypatch.setattr(skymason.planner.structure_file, "open", lambda *a, **k: read.append(a), raising=False)
    t = time.monotonic()
    with pytest.raises(StructureError, match="104,857,600 bytes; structure files are at most 16,777,216") as e:
        read_structure_file(f)
    assert e.value.rule == "limit" and not read and time.monotonic() - t < 1


def test_counts_are_limited(capsys, tmp_path, monkeypatch):
    monkeypatch.setattr(limits, "MAX_DEPENDENCIES", 3)
    bad_file(capsys, tmp_path, GOOD.replace("  - [100, 2]\n", "  - [100, 2]\n" * 4), "dependencies has 4 entries; at most 3")
    monkeypatch.setattr(limits, "MAX_BRICKS", 4)
    bad_file(capsys, tmp_path, GOOD, "more than 4 bricks")
    with pytest.raises(StructureError, match="bricks"):
        load_structure("gen:segments=3,layers=4,length=4")


def test_not_regular_files(capsys):
    one_line(capsys, ["graph", "--structure", "/dev/zero"], "/dev/zero: not a regular file")
    one_line(capsys, ["graph", "--structure", "/"], "not a regular file")
    one_line(capsys, ["graph", "--structure", "nope.yaml"], "nope.yaml: cannot read file")
    one_line(capsys, ["graph", "--structure", "x" * 5000], "at most 4,096")
    one_line(capsys, ["graph", "--structure", "a\0b.yaml"], "not a usable path")


@pytest.mark.parametrize("spec, needles", [
    ("gen:segments=1,layers=1,length=1e308", ("length must be a finite number 0.3..100,000 m",)),
    ("gen:mix=red:nan", ("mix weight of red must be a number",)),
    ("gen:mix=red:inf/green:1", ("mix weight of red",)),
    ("gen:mix=red:1/red:2", ("appears twice",)),
    ("gen:segments=2,segments=3", ("given twice",)),
    ("gen:zigzag=maybe", ("zigzag must be true or false",)),
    ("gen:layers=1.5", ("layers must be a whole number",)),
    ("gen:segments=10000,length=100", ("reach beyond 100,000 m",)),
    ("gen:seed=" + "9" * 5000, ("at most 4,096",)),
])
def test_bad_generator_specs(capsys, spec, needles):
    one_line(capsys, ["graph", "--json", "--structure", spec], *needles)


# -- the reports: command lines -------------------------------------------------------------------
@pytest.mark.parametrize("argv, needles", [
    (["run", "--crash", "1@1.2.3"], ("--crash '1@1.2.3': expected UAV@SECONDS",)),
    (["run", "--outage", "1@.:1"], ("--outage '1@.:1': expected UAV@SECONDS:DURATION",)),
    (["run", "--crash", "1@inf"], ("--crash",)),
    (["run", "--crash", "1@1e9"], ("--crash", "604,800 s")),
    (["run", "--outage", "1@0:0"], ("--outage", "duration > 0")),
    (["run", "--uavs", "99999999999"], ("--uavs: 1..250 UAVs",)),
    (["run", "--uavs", "100000"], ("--uavs: 1..250 UAVs",)),
    (["run", "--uavs", "0"], ("--uavs",)),
    (["run", "--pick-s", "1e308"], ("--pick-s: must be a pick attempt of 0..600 s",)),
    (["run", "--place-s", "nan"], ("--place-s",)),
    (["run", "--wait", "1e-9"], ("--wait: must be a retry delay of 0.01..600 s",)),
    (["run", "--speed", "inf"], ("--speed",)),
    (["run", "--fault-margin", "1e308"], ("--fault-margin",)),
    (["run", "--crash", "1@10", "--crash", "1@1000"], ("--crash: UAV 1 crashes twice (1@10 and 1@1000)",)),
    (["run", "--events", ""], ("--events: needs a file name",)),
    (["run", "--plot", "x.abc"], ("--plot 'x.abc': a picture file name",)),
    (["graph", "--out", "x.abc"], ("--out 'x.abc'",)),
    (["run", "--backend", "mavlink", "--origin", "999,0,0"], ("--origin '999,0,0': latitude must be -90..90",)),
    (["run", "--uavs", "x"], ("argument --uavs: invalid int value: 'x'", "skymason run --help")),
    (["run", "--no-such-option"], ("unrecognized arguments",)),
    (["partition", "--uavs", "100000"], ("--uavs: 1..250",)),
    (["experiment", "table1", "--jobs", "100000"], ("--jobs must be 0..256",)),
    (["experiment", "table1", "--uavs", "100000"], ("--uavs",)),
    (["run", "--crash", "1@\x1b[2J"], ("--crash '1@\\x1b[2J'",)),  # a terminal escape, shown escaped
])
def test_bad_options_are_named(capsys, argv, needles):
    one_line(capsys, argv, *needles)


@pytest.mark.parametrize("argv, needles", [
    (["--home", "999,999,0"], ("--home '999,999,0': latitude must be -90..90",)),
    (["--home", "47,8,1e308"], ("--home", "altitude")),
    (["--vehicles", "100000"], ("--vehicles must be 1..250",)),
    (["--crash", "1@10", "--crash", "1@1000"], ("UAV 1 crashes twice",)),
    (["--crash", "1@nan"], ("--crash '1@nan'",)),
    (["--duration", "1e308"], ("--duration must be 0..",)),
    (["--spawn", "1e308,0"], ("--spawn",)),
    (["--speed", "inf"], ("--speed must be a number",)),
    (["--vehicles", "x"], ("argument --vehicles/-n: invalid int value",)),
])
def test_mock_autopilot_options(capsys, argv, needles):
    one_line(capsys, ["mock-autopilot", "--structure", "none", "--duration", "0", *argv], *needles)


def test_end_to_end_exit_codes(tmp_path):
    """Through a real process: status 2 and one line, for a bad file, a bad UAV count and the
    mock's bad home (which used to die of struct.error and exit 0)."""
    f = tmp_path / "bin.yaml"
    f.write_bytes(b"\x00\xff" * 10)
    for args in (["run", "--structure", str(f)], ["run", "--uavs", "100000"],
                 ["mock-autopilot", "--home", "999,999,0", "--duration", "1", "--structure", "none"],
                 ["run", "--uavs", "x"]):
        p = subprocess.run([sys.executable, "-m", "skymason.mission", *args], capture_output=True, text=True, timeout=60)
        assert p.returncode == 2, (args, p.stderr)
        lines = p.stderr.splitlines()
        assert len(lines) == 1 and lines[0].startswith("skymason: error: "), (args, p.stderr)


def test_config_and_fault_parsers():
    assert parse_crash("2@60.5").at_s == 60.5 and parse_crash("2@6e1").at_s == 60.0 and parse_crash("1@.5").at_s == 0.5
    assert parse_outage("1@30:45").duration_s == 45.0
    for bad in ("1@1.2.3", "1@.", "1@inf", "1@nan", "-1@3", "1@-3", "99999999999@1"):
        with pytest.raises(ConfigError, match="--crash"):
            parse_crash(bad)
    with pytest.raises(ConfigError, match="--uavs"):
        MissionConfig(uavs=True).validate()


# -- property-based fuzzing ----------------------------------------------------------------------
_scalars = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-2**70, max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12),
    st.sampled_from([1e308, -1e308, 0.3, 2.4, 100.2, 2**31, "red", "blue", "orange", ".inf", "", "1e308"]),
)
_values = st.recursive(_scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                         st.dictionaries(st.text(max_size=8), inner, max_size=4)),
                       max_leaves=12)
_plausible = st.one_of(  # values of the right kind, so that the geometry checks are reached too
    st.integers(0, 4), st.floats(-1.0, 5.0), st.sampled_from(["red", "green", "blue", "orange", True, False]),
    st.lists(st.floats(-10.0, 10.0), min_size=3, max_size=3), st.lists(st.integers(1, 6), min_size=2, max_size=2),
    st.lists(st.sampled_from(["red", "green", "blue", "orange"]), max_size=6))
_KEYS = ["name", "gripper_length_m", "rows_across_segments", "origin", "stock", "segments", "rows", "bricks",
         "dependencies", "id", "type", "segment", "layer", "start_m", "types", "heading_deg", "length_m", "safe_point"]


@st.composite
def _mutated(draw):
    """A good structure, with a few values replaced by random ones, at random paths."""
    data = yaml.safe_load(GOOD)
    for _ in range(draw(st.integers(1, 3))):
        node = data
        while True:
            keys = list(node) if isinstance(node, dict) else list(range(len(node)))
            if not keys:
                break
            k = draw(st.sampled_from(keys))
            if isinstance(node[k], (dict, list)) and draw(st.booleans()):
                node = node[k]
                continue
            node[k] = draw(st.one_of(_plausible, _values))
            break
        if isinstance(node, dict) and draw(st.booleans()):
            node[draw(st.sampled_from(_KEYS))] = draw(st.one_of(_plausible, _values))
    return data


def _clean(exc: BaseException) -> None:
    msg = str(exc)
    assert isinstance(exc, SkymasonError), repr(exc)
    assert "\n" not in msg and len(msg) < 600, msg


EXAMPLES = int(os.environ.get("SKYMASON_FUZZ_EXAMPLES", "300"))
"""Examples per fuzz test (6 tests; ~25 s in all at 300). More: SKYMASON_FUZZ_EXAMPLES=5000."""

_FUZZ = settings(max_examples=EXAMPLES, deadline=10_000, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                          HealthCheck.too_slow])


@_FUZZ
@given(data=_mutated(), form=st.sampled_from([".yaml", ".json"]))
def test_fuzz_mutated_structure_files(data, form):
    try:
        text = yaml.safe_dump(data) if form == ".yaml" else json.dumps(data)
    except (ValueError, TypeError):  # not representable (json.dumps writes NaN, which our reader refuses)
        return
    try:
        s = structure_from_dict(parse_structure_text(text, form, source="fuzz"), source="fuzz")
    except Exception as exc:  # noqa: BLE001  (the property: only our one-line domain errors)
        _clean(exc)
        event(f"refused: {exc.rule}")
    else:
        event("valid")
        assert isinstance(s, Structure) and 0 < len(s) <= limits.MAX_BRICKS


@_FUZZ
@given(text=st.one_of(
    st.binary(max_size=300),
    st.lists(st.sampled_from(list("[]{}:,-&*!|>'\"#\n\t ab1.e") + ["  - ", "id: ", "\x00", "\ufeff", "<<: *a"]),
             max_size=120).map("".join),
    st.builds(lambda cut, ins: GOOD[:cut] + ins + GOOD[cut:], st.integers(0, len(GOOD)),
              st.sampled_from(["&a ", "*a", "!!python/object:x ", "[", "]", "{", ": :", "\n---\n", "\t", "\x85",
                               "!!binary aGk= ", "? [a]\n: 1\n", "1e999", "0x", "yes", "~"]))),
    suffix=st.sampled_from([".yaml", ".json", ".toml"]))
def test_fuzz_random_structure_files(tmp_path, text, suffix):
    f = tmp_path / f"fuzz{suffix}"
    f.write_bytes(text if isinstance(text, bytes) else text.encode("utf-8", "surrogatepass"))
    try:
        read_structure_file(f)
    except Exception as exc:  # noqa: BLE001
        _clean(exc)
        event(f"refused: {exc.rule}")
    else:
        event("valid")


class _Validated(Exception):
    """Raised instead of flying: the command line passed every check."""


def _stop(*_a, **_k):
    raise _Validated


_NUM = st.one_of(st.sampled_from(["1", "2", "3", "0.5", "4.2", "10", "0"]),  # often valid
                 st.sampled_from(["-1", "1e308", "-1e308", "nan", "inf", "1e-9", "250", "251", "99999999999", "", "x",
                                  "1.2.3", "0x10"]),
                 st.floats(allow_nan=True, allow_infinity=True).map(repr), st.integers(-10**12, 10**12).map(str))
_FAULT = st.one_of(st.sampled_from(["1@10", "2@60", "1@1.2.3", "1@.:1", "1@30:45", "9@1", "1@inf", "@", "", "1@1e9",
                                    "0@1", "1@10:0", "3@1:1e308"]),
                   st.text(st.sampled_from(list("0123456789@:.e-+ ")), max_size=10))
_STRUCTURES = st.sampled_from(["icuas2020", "mbzirc2020", "icuas2020-split", "nope", "", "/dev/zero", "/",
                               "gen:segments=1,layers=2,length=3", "gen:segments=2,layers=2,length=1e308",
                               "gen:mix=red:nan", "gen:segments=x", "gen:layers=0", "gen:segments=99999,layers=99999",
                               "gen:mix=blue:1/orange:0", "GOOD", "BAD"])
_RUN_OPTIONS = {
    "--uavs": _NUM, "--fail-prob": _NUM, "--seed": _NUM, "--speed": _NUM, "--pick-s": _NUM, "--place-s": _NUM,
    "--fault-margin": _NUM, "--wait": _NUM, "--max-attempts": _NUM, "--link-timeout": _NUM, "--threshold": _NUM,
    "--liveness": _NUM, "--stall-timeout": _NUM, "--speedup": _NUM, "--gripper-offset": _NUM,
    "--min-clearance": _NUM, "--crash": _FAULT, "--outage": _FAULT, "--structure": _STRUCTURES,
    "--strategy": st.sampled_from(["centralized", "decentralized", "x"]),
    "--heuristic": st.sampled_from(["h0", "h3", "h4", "h9", ""]),
    "--partition": st.sampled_from(["metis", "layered", "nope"]),
    "--policy": st.sampled_from(["uniform", "cautious", "nope"]),
    "--preset": st.sampled_from(["paper", "nope"]),
    "--events": st.sampled_from(["", " ", "ev.jsonl", "no/such/dir/ev.jsonl"]),
    "--plot": st.sampled_from(["", "m.png", "m.abc"]),
    "--backend": st.sampled_from(["sim", "mavlink", "mavsdk", "x"]),
    "--origin": st.sampled_from(["47.4,8.5,488", "999,999,0", "nan,0,0", "1,2", "x", "0,0,1e308"]),
    "--connect": st.sampled_from(["udpin:127.0.0.1:1", "nonsense", ""]),
    "--signing-key": st.sampled_from(["00" * 32, "short", ""]),
    "--json": None, "--no-risky": None, "--confirm-place": None,
}
_GRAPH_OPTIONS = {"--structure": _STRUCTURES, "--json": None, "--out": st.sampled_from(["g.png", "", "g.txt", "g"])}
_PARTITION_OPTIONS = {"--structure": _STRUCTURES, "--uavs": _NUM, "--seed": _NUM, "--json": None,
                      "--method": st.sampled_from(["metis", "sparse", "layered", "columns", "nope"]),
                      "--out": st.sampled_from(["p.png", "", "p.txt"])}
_MOCK_OPTIONS = {
    "--vehicles": _NUM, "--speedup": _NUM, "--fail-prob": _NUM, "--packet-loss": _NUM, "--seed": _NUM,
    "--target-port": _NUM, "--bind-port-base": _NUM, "--gcs-port": _NUM, "--first-sysid": _NUM,
    "--duration": _NUM, "--spawn-spacing": _NUM, "--speed": _NUM, "--climb-rate": _NUM, "--stock-radius": _NUM,
    "--max-wall-rate": _NUM, "--crash": _FAULT, "--outage": _FAULT,
    "--home": st.sampled_from(["47.4,8.5,488", "999,999,0", "nan,0,0", "89.9,179.9,0", "1,2", "0,0,1e308"]),
    "--spawn": st.sampled_from(["0,0", "1e308,0", "nan,1", "1", "-100000,100000"]),
    "--structure": st.sampled_from(["none", "icuas2020", "nope", "gen:mix=red:nan", "/dev/zero", "BAD"]),
    "--autopilot": st.sampled_from(["px4", "ardupilot", "x"]), "--profile": st.sampled_from(["default", "strict"]),
    "--shared-port": None, "--quiet": None,
}


@st.composite
def _argv(draw, options: dict):
    out = []
    for name in draw(st.lists(st.sampled_from(sorted(options)), max_size=6)):
        if options[name] is None:
            out.append(name)
        else:
            v = draw(options[name])
            out += [f"{name}={v}"] if v.startswith("-") or not v else [name, v]
    return out


@pytest.fixture
def no_flight(monkeypatch, tmp_path):
    """Missions, pictures and the mock fleet replaced by a 'validated' marker; files in tmp_path."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "good.yaml").write_text(GOOD)
    (tmp_path / "bad.yaml").write_text(GOOD.replace("id: 100", "id: 100.5"))
    monkeypatch.setattr(skymason.mission.runner, "simulate", _stop)
    monkeypatch.setattr(skymason.mission.mavlink_backend, "fly", _stop)
    monkeypatch.setattr(skymason.mission.drawing, "draw_graph", lambda *a, **k: None)
    importlib.import_module("skymason.planner.partition")  # imported once, not inside a timed example

    async def no_run(*_a, **_k):
        raise _Validated

    monkeypatch.setattr(mock_cli, "_run", no_run)
    return tmp_path


def _check_cli(argv: list[str]) -> None:
    argv = [{"GOOD": "good.yaml", "BAD": "bad.yaml"}.get(a, a) for a in argv]
    err, out = io.StringIO(), io.StringIO()
    t = time.monotonic()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            rc = main(argv)
        except _Validated:
            event("valid: reached the mission")
            return
        except SystemExit as exc:  # argparse
            rc = exc.code
        except Exception as exc:  # noqa: BLE001
            raise AssertionError(f"{argv}: {exc!r}") from exc
    lines = err.getvalue().splitlines()
    assert time.monotonic() - t < 20, argv
    if rc == 0 and argv[0] in ("graph", "partition"):
        event("valid: printed")
        return
    event("refused")
    assert rc == 2, (argv, rc, err.getvalue())
    assert len(lines) == 1 and lines[0].startswith("skymason: error: "), (argv, err.getvalue())


@_FUZZ
@given(argv=_argv(_RUN_OPTIONS))
def test_fuzz_run_command_line(no_flight, argv):
    _check_cli(["run", *argv])


@_FUZZ
@given(command=st.sampled_from(["graph", "partition"]), data=st.data())
def test_fuzz_graph_and_partition_command_lines(no_flight, command, data):
    _check_cli([command, *data.draw(_argv(_GRAPH_OPTIONS if command == "graph" else _PARTITION_OPTIONS))])


@_FUZZ
@given(argv=_argv(_MOCK_OPTIONS))
def test_fuzz_mock_autopilot_command_line(no_flight, argv):
    _check_cli(["mock-autopilot", *argv])


def test_fuzz_markers_are_reached(no_flight):
    """The fuzzers above do reach the point where a mission would start."""
    for argv in (["run"], ["run", "--backend", "mavlink"], ["mock-autopilot", "--structure", "none"]):
        with pytest.raises(_Validated):
            main(argv)


def test_a_dashdash_value_is_one_line_not_a_traceback(capsys):
    """Found by the fuzzer: argparse turns `--crash=--` into a list, which crashed the parser."""
    for argv in (["run", "--crash=--"], ["run", "--events=--"], ["mock-autopilot", "--home=--"]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "'--' is not a value" in err

"""Structures from YAML, JSON or TOML files.

The format (YAML shown; JSON and TOML are the same keys)::

    name: garden-wall            # optional, defaults to the file name
    gripper_length_m: 0.30       # optional (constraint 3)
    rows_across_segments: true   # optional: rows run on where two segments' bricks touch
                                 # (corners, joints); false: each segment a wall of its own
    stock: [-8.0, 1.8, 0.0]      # pick point, local NED metres
    pads:                        # optional: the stock area's pick pads, one per UAV of a
      - [-8.0, -1.7, 0.0]        # deconflicted mission (--deconflict), local NED metres,
      - [-8.0, 1.8, 0.0]         # at least 2 x --separation-m apart (default: a row through
      - [-8.0, 5.3, 0.0]         # the stock point, 2 x separation + 0.5 m apart)
    origin: [47.3977, 8.5456, 488.0]  # optional: latitude, longitude (deg), altitude (m AMSL)
                                 # of the local NED origin; MAVLink vehicles share this frame
    segments:
      - id: 1
        origin: [0.0, 0.0, 0.0]  # base start point, local NED metres (down < 0 on a support)
        heading_deg: 90          # direction the segment runs: 0 north, 90 east
        length_m: 3.6
        safe_point: [-2.0, 1.8, -1.6]   # optional approach point
    rows:                        # touching bricks, ids given in order
      - {segment: 1, layer: 0, start_m: 0.0, types: [green, blue, blue, green]}
    bricks:                      # and/or single bricks with explicit ids
      - {id: 100, type: red, segment: 1, layer: 1, start_m: 0.0}
    dependencies:                # optional expert constraints: [i, j] = i after j
      - [100, 2]

Every error names the file, the brick when there is one, and the rule it breaks. Files are
untrusted input: size, nesting, aliases, duplicate keys, counts, ranges and types are checked
against :mod:`skymason.planner.limits` before any work (rule ``limit`` when a limit is passed).
"""

from __future__ import annotations

import json
import math
import stat
import tomllib
from pathlib import Path
from typing import Any

from skymason.planner import limits
from skymason.planner.bounded_yaml import load_yaml
from skymason.planner.errors import StructureError
from skymason.planner.geometry import Ned
from skymason.planner.brick_rows import rows_to_bricks
from skymason.planner.structure import BrickType, Segment, Structure

__all__ = ["read_structure_file", "structure_from_dict", "structure_to_dict", "parse_structure_text"]

_short = limits.short


def read_structure_file(path: str | Path) -> Structure:
    """Read and validate a YAML (``.yaml``/``.yml``), JSON (``.json``) or TOML (``.toml``)
    structure file, within :mod:`skymason.planner.limits`: a regular file of at most
    ``MAX_FILE_BYTES``, UTF-8, refused before it is read if it is larger."""
    p = Path(path)
    src = str(p)
    try:
        st = p.stat()
    except OSError as exc:
        raise StructureError(f"cannot read file: {exc.strerror or exc}", rule="file", source=src) from None
    except ValueError as exc:  # e.g. an embedded NUL
        raise StructureError(f"not a usable path: {exc}", rule="file", source=src) from None
    if not stat.S_ISREG(st.st_mode):
        raise StructureError("not a regular file (structure files are YAML, JSON or TOML files)", rule="file", source=src)
    too_big = (f"structure files are at most {limits.MAX_FILE_BYTES:,} bytes "
               f"({limits.MAX_FILE_BYTES // 2**20} MiB)")
    if st.st_size > limits.MAX_FILE_BYTES:
        raise StructureError(f"file is {st.st_size:,} bytes; {too_big}", rule="limit", source=src)
    try:
        with open(p, "rb") as f:
            raw = f.read(limits.MAX_FILE_BYTES + 1)  # the file may have grown since stat
    except OSError as exc:
        raise StructureError(f"cannot read file: {exc.strerror or exc}", rule="file", source=src) from None
    if len(raw) > limits.MAX_FILE_BYTES:
        raise StructureError(f"file is larger than {too_big}", rule="limit", source=src)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise StructureError(f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start}); structure files "
                             f"are UTF-8 YAML, JSON or TOML", rule="format", source=src) from None
    data = parse_structure_text(text, p.suffix.lower(), source=src)
    return structure_from_dict(data, source=src, default_name=p.stem)


def parse_structure_text(text: str, suffix: str = ".yaml", *, source: str | None = None) -> Any:
    """The parsed contents of a structure file's ``text`` (``suffix`` ``.toml``, ``.json``, else
    YAML), with duplicate keys, YAML aliases, nesting and size within :mod:`skymason.planner.limits`."""
    if len(text) > limits.MAX_FILE_BYTES:
        raise StructureError(f"text is longer than {limits.MAX_FILE_BYTES:,} characters", rule="limit", source=source)
    if suffix in (".toml", ".json"):
        # Every JSON/TOML value but the first follows a comma, a bracket, a brace or (TOML) an '=':
        # an upper bound on the values, before the parser builds them all.
        bound = sum(text.count(c) for c in ",[{=") + 1
        if bound > limits.MAX_VALUES:
            raise StructureError(f"more than {limits.MAX_VALUES:,} values (counting commas, brackets and '=')",
                                 rule="limit", source=source)
    if suffix == ".toml":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise StructureError(f"not valid TOML: {' '.join(str(exc).split())}", rule="format", source=source) from None
        except RecursionError:
            raise StructureError(f"arrays nest more than {limits.MAX_NESTING} deep", rule="format", source=source) from None
        except ValueError as exc:  # e.g. an integer of more digits than Python converts
            raise StructureError(f"not valid TOML: {_short(str(exc), 120)}", rule="format", source=source) from None
        _check_tree(data, source)
        return data
    if suffix == ".json":
        def pairs(items: list[tuple[str, Any]]) -> dict[str, Any]:
            out: dict[str, Any] = {}
            for k, v in items:
                if k in out:
                    raise StructureError(f"duplicate key {_short(k)} (each key may appear once in an object)",
                                         rule="format", source=source)
                out[k] = v
            return out

        def constant(name: str) -> Any:
            raise StructureError(f"{name} is not a JSON number", rule="format", source=source)

        try:
            data = json.loads(text, object_pairs_hook=pairs, parse_constant=constant)
        except StructureError:
            raise
        except json.JSONDecodeError as exc:
            raise StructureError(f"not valid JSON: line {exc.lineno}, column {exc.colno}: {exc.msg}", rule="format",
                                 source=source) from None
        except RecursionError:
            raise StructureError(f"arrays and objects nest more than {limits.MAX_NESTING} deep", rule="format",
                                 source=source) from None
        except ValueError as exc:
            raise StructureError(f"not valid JSON: {_short(str(exc), 120)}", rule="format", source=source) from None
        _check_tree(data, source)
        return data
    return load_yaml(text, source)


def _check_tree(data: Any, source: str | None) -> None:
    """Nesting depth and value count of parsed JSON/TOML, without recursion."""
    stack = [(data, 0)]
    count = 0
    while stack:
        v, depth = stack.pop()
        count += 1
        if count > limits.MAX_VALUES:
            raise StructureError(f"more than {limits.MAX_VALUES:,} values", rule="limit", source=source)
        if isinstance(v, (dict, list)):
            if depth >= limits.MAX_NESTING:
                raise StructureError(f"lists and mappings nest more than {limits.MAX_NESTING} deep", rule="format",
                                     source=source)
            stack.extend((x, depth + 1) for x in (v.values() if isinstance(v, dict) else v))


# -- field checks: each names the field, the value (cut short) and the rule -------------------
_COORD = f"|x| <= {limits.MAX_COORD_M:,.0f} m"


def _err(message: str, src: str | None, brick: int | None = None, rule: str = "format") -> StructureError:
    return StructureError(message, rule=rule, brick=brick, source=src)


def _num(value: Any, what: str, src: str | None, lo: float, hi: float, rule: str, *, lo_open: bool = False,
         brick: int | None = None) -> float:
    v = limits.check_number(value, lo, hi, lo_open=lo_open)
    if v is not None:
        return v
    if isinstance(value, float) and not math.isfinite(value):
        raise _err(f"{what} is non-finite ({value}); it must be a finite number, {rule}", src, brick)
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        raise _err(f"{what} is out of range ({_short(value)}); {rule}", src, brick,
                   rule="limit" if abs(value) > hi else "format")
    raise _err(f"{what} must be a number ({rule}), got {_short(value)}", src, brick)


def _whole(value: Any, what: str, src: str | None, lo: int, hi: int, *, brick: int | None = None) -> int:
    v = limits.check_whole(value, lo, hi)
    if v is None:
        raise _err(f"{what} must be a whole number {lo}..{hi:,}, got {_short(value)}", src, brick)
    return v


def _list(value: Any, what: str, src: str | None, most: int) -> list[Any]:
    if value is None:
        return []
    if not isinstance(value, list):
        raise _err(f"{what} must be a list, got {_short(value)}", src)
    if len(value) > most:
        raise _err(f"{what} has {len(value):,} entries; at most {most:,}", src, rule="limit")
    return value


def _mapping(value: Any, what: str, src: str | None, known: set[str], required: set[str], brick: int | None = None,
             ) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise _err(f"{what} must be a mapping, got {_short(value)}", src, brick)
    unknown = [k for k in value if k not in known]
    if unknown:
        raise _err(f"{what}: unknown key(s) {_short(sorted(map(str, unknown)))}; known: {sorted(known)}", src, brick)
    missing = sorted(required - set(value))
    if missing:
        raise _err(f"{what} is missing {', '.join(repr(m) for m in missing)}", src, brick)
    return value


def _ned(value: Any, what: str, src: str | None, brick: int | None = None) -> Ned:
    if not (isinstance(value, (list, tuple)) and len(value) == 3):
        raise _err(f"{what} must be [north_m, east_m, down_m], got {_short(value)}", src, brick)
    return Ned(*(_num(v, f"{what} {axis}", src, -limits.MAX_COORD_M, limits.MAX_COORD_M, _COORD, brick=brick)
                 for v, axis in zip(value, ("north_m", "east_m", "down_m"))))


def _type(name: Any, src: str | None, brick: int | None) -> BrickType:
    known = ", ".join(t.name.lower() for t in BrickType)
    if not isinstance(name, str):
        raise _err(f"brick type must be a name ({known}), got {_short(name)}", src, brick, rule="unknown-type")
    try:
        return BrickType.parse(name)
    except KeyError:
        raise _err(f"unknown brick type {_short(name)} (known: {known})", src, brick, rule="unknown-type") from None


def _name(value: Any, src: str | None) -> str:
    if not isinstance(value, str):
        raise _err(f"name must be a string, got {_short(value)}", src)
    if len(value) > limits.MAX_NAME_CHARS:
        raise _err(f"name has {len(value):,} characters; at most {limits.MAX_NAME_CHARS}", src, rule="limit")
    if not value.strip() or not value.isprintable():
        raise _err(f"name must be printable text, without control characters, got {_short(value)}", src)
    return value


_SEGMENT_KEYS = {"id", "origin", "heading_deg", "length_m", "safe_point"}
_ROW_KEYS = {"segment", "layer", "start_m", "types"}
_BRICK_KEYS = {"id", "type", "segment", "layer", "start_m"}
_LAYER = f"0..{limits.MAX_LAYER}"


def structure_from_dict(data: Any, *, source: str | None = None, default_name: str = "structure") -> Structure:
    """Build a structure from the parsed file contents (see the module docstring).

    Every value is checked for its type and range (:mod:`skymason.planner.limits`) before any brick is
    built: whole numbers are never truncated, booleans are not numbers, counts are bounded."""
    src = source
    if not isinstance(data, dict):
        raise _err(f"top level must be a mapping, got {_short(data)}", src)
    known = {"name", "gripper_length_m", "rows_across_segments", "origin", "stock", "pads", "segments", "rows",
             "bricks", "dependencies"}
    unknown = [k for k in data if k not in known]
    if unknown:
        raise _err(f"unknown key(s) {_short(sorted(map(str, unknown)))}; known: {sorted(known)}", src)
    name = _name(data["name"], src) if "name" in data else default_name
    if "stock" not in data:
        raise _err("missing 'stock'", src)
    stock = _ned(data["stock"], "stock", src)
    pads_in = data.get("pads", [])
    if not isinstance(pads_in, list):
        raise _err(f"pads must be a list of [north_m, east_m, down_m], got {_short(pads_in)}", src)
    if len(pads_in) > limits.MAX_PADS:
        raise _err(f"{len(pads_in):,} pick pads; at most {limits.MAX_PADS:,}", src, rule="limit")
    pads = [_ned(p, f"pad {k}", src) for k, p in enumerate(pads_in, 1)]
    gripper = _num(data.get("gripper_length_m", 0.30), "gripper_length_m", src, 0.0, limits.MAX_GRIPPER_M,
                   f"0 < gripper_length_m <= {limits.MAX_GRIPPER_M:g} m", lo_open=True)
    across = data.get("rows_across_segments", True)
    if not isinstance(across, bool):
        raise _err(f"rows_across_segments must be true or false, got {_short(across)}", src)
    geo = None
    if data.get("origin") is not None:
        o = data["origin"]
        if not (isinstance(o, (list, tuple)) and len(o) == 3):
            raise _err(f"origin must be [latitude_deg, longitude_deg, altitude_m], got {_short(o)}", src)
        lat = _num(o[0], "origin latitude", src, -90.0, 90.0, "-90 <= latitude <= 90")
        lon = _num(o[1], "origin longitude", src, -180.0, 180.0, "-180 <= longitude <= 180")
        alt = _num(o[2], "origin altitude", src, -limits.MAX_ALTITUDE_M, limits.MAX_ALTITUDE_M,
                   f"|altitude| <= {limits.MAX_ALTITUDE_M:,.0f} m")
        geo = (lat, lon, alt)
    raw_segments = _list(data.get("segments"), "segments", src, limits.MAX_SEGMENTS)
    raw_rows = _list(data.get("rows"), "rows", src, limits.MAX_BRICKS)
    raw_bricks = _list(data.get("bricks"), "bricks", src, limits.MAX_BRICKS)
    raw_deps = _list(data.get("dependencies"), "dependencies", src, limits.MAX_DEPENDENCIES)

    segments: list[Segment] = []
    safe: dict[int, Ned] = {}
    for i, s in enumerate(raw_segments):
        what = f"segment #{i + 1}"
        s = _mapping(s, what, src, _SEGMENT_KEYS, {"id", "origin", "length_m"})
        sid = _whole(s["id"], f"{what} id", src, 0, limits.MAX_ID)
        what = f"segment {sid}"
        origin = _ned(s["origin"], f"{what} origin", src)
        heading = _num(s.get("heading_deg", 0.0), f"{what} heading_deg", src, -limits.MAX_HEADING_DEG,
                       limits.MAX_HEADING_DEG, f"|heading_deg| <= {limits.MAX_HEADING_DEG:g}")
        length = _num(s["length_m"], f"{what} length_m", src, 0.0, limits.MAX_COORD_M,
                      f"0 < length_m <= {limits.MAX_COORD_M:,.0f} m", lo_open=True)
        segments.append(Segment(sid, origin, math.radians(heading), length))
        if s.get("safe_point") is not None:
            safe[sid] = _ned(s["safe_point"], f"{what} safe_point", src)
    if not segments:
        raise _err("no segments", src)

    rows: list[tuple[int, int, float, list[BrickType]]] = []
    count = len(raw_bricks)
    for i, r in enumerate(raw_rows):
        what = f"row #{i + 1}"
        r = _mapping(r, what, src, _ROW_KEYS, {"segment", "layer", "types"})
        types = r["types"]
        if not isinstance(types, list):
            raise _err(f"{what}: 'types' must be a list of brick types, got {_short(types)}", src)
        count += len(types)
        if count > limits.MAX_BRICKS:
            raise _err(f"more than {limits.MAX_BRICKS:,} bricks (rows and bricks together)", src, rule="limit")
        rows.append((_whole(r["segment"], f"{what} segment", src, 0, limits.MAX_ID),
                     _whole(r["layer"], f"{what} layer", src, 0, limits.MAX_LAYER),
                     _num(r.get("start_m", 0.0), f"{what} start_m", src, -limits.MAX_COORD_M, limits.MAX_COORD_M, _COORD),
                     [_type(t, src, None) for t in types]))
    explicit: list[tuple[int, BrickType, int, int, float]] = []
    for i, b in enumerate(raw_bricks):
        bid = limits.check_whole(b.get("id"), 0, limits.MAX_ID) if isinstance(b, dict) else None
        b = _mapping(b, f"brick #{i + 1}", src, _BRICK_KEYS, _BRICK_KEYS, brick=bid)
        bid = _whole(b["id"], f"brick #{i + 1} id", src, 0, limits.MAX_ID)
        explicit.append((bid, _type(b["type"], src, bid),
                         _whole(b["segment"], "segment", src, 0, limits.MAX_ID, brick=bid),
                         _whole(b["layer"], "layer", src, 0, limits.MAX_LAYER, brick=bid),
                         _num(b["start_m"], "start_m", src, -limits.MAX_COORD_M, limits.MAX_COORD_M, _COORD, brick=bid)))
    deps: list[tuple[int, int]] = []
    for d in raw_deps:
        if not (isinstance(d, list) and len(d) == 2):
            raise _err(f"dependency {_short(d)} must be a pair [i, j] of brick ids", src)
        deps.append((_whole(d[0], f"dependency {_short(d)}: brick id", src, 0, limits.MAX_ID),
                     _whole(d[1], f"dependency {_short(d)}: brick id", src, 0, limits.MAX_ID)))

    # Row bricks are numbered in order from 1, skipping the ids of explicit bricks.
    used = {b[0] for b in explicit}
    bricks: list[tuple[int, BrickType, int, int, float]] = []
    next_id = 1
    for seg, layer, start, row_types in rows:
        while next_id in used:
            next_id += 1
        expanded = rows_to_bricks([(seg, layer, start, row_types)], first_id=next_id)
        for e in expanded:
            if e[0] in used:
                raise _err("duplicate brick id (from a row)", src, e[0], rule="duplicate-id")
            used.add(e[0])
        bricks.extend(expanded)
        next_id = expanded[-1][0] + 1 if expanded else next_id
    bricks.extend(explicit)
    struct = Structure.build(
        name, segments, bricks, stock=stock, safe_points=safe, gripper_length_m=gripper, source=src,
        rows_across_segments=across, geo_origin=geo, extra_dependencies=deps, pads=pads,
    )
    # The assembly graph must be acyclic; checked here so a bad file fails when read.
    from skymason.planner.assembly_graph import AssemblyGraph

    AssemblyGraph(struct, source=src)
    return struct


def structure_to_dict(structure: Structure) -> dict[str, Any]:
    """The file representation of ``structure`` (round-trips through :func:`structure_from_dict`)."""
    return {
        "name": structure.name,
        "gripper_length_m": structure.gripper_length_m,
        "rows_across_segments": structure.rows_across_segments,
        **({"origin": list(structure.geo_origin)} if structure.geo_origin is not None else {}),
        "stock": list(structure.stock.as_tuple()),
        **({"pads": [list(p.as_tuple()) for p in structure.pads]} if structure.pads else {}),
        "segments": [
            {
                "id": s.id, "origin": list(s.origin.as_tuple()), "heading_deg": math.degrees(s.heading_rad),
                "length_m": s.length_m, "safe_point": list(structure.safe_points[s.id].as_tuple()),
            }
            for s in structure.segments
        ],
        "bricks": [
            {"id": b.id, "type": b.type.name.lower(), "segment": b.segment, "layer": b.layer, "start_m": b.start_m}
            for b in structure.bricks
        ],
        "dependencies": [list(d) for d in structure.extra_dependencies],
    }

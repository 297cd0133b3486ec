"""Structures from YAML or TOML files.

The format (YAML shown; TOML is the same keys)::

    name: garden-wall            # optional, defaults to the file name
    gripper_length_m: 0.30       # optional (constraint 3)
    rows_across_segments: true   # optional: rows run on where two segments' bricks touch
                                 # (corners, joints); false: each segment a wall of its own
    stock: [-8.0, 1.8, 0.0]      # pick point, local NED metres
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

Every error names the file, the brick when there is one, and the rule it breaks.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

import yaml

from planner.errors import StructureError
from planner.geometry import Ned
from planner.library import rows_to_bricks
from planner.structure import BrickType, Segment, Structure

__all__ = ["read_structure_file", "structure_from_dict", "structure_to_dict"]


def read_structure_file(path: str | Path) -> Structure:
    """Read and validate a YAML (``.yaml``/``.yml``/``.json``) or TOML (``.toml``) structure file."""
    p = Path(path)
    src = str(p)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise StructureError(f"cannot read file: {exc.strerror}", rule="file", source=src) from None
    try:
        data = tomllib.loads(text) if p.suffix.lower() == ".toml" else yaml.safe_load(text)
    except (tomllib.TOMLDecodeError, yaml.YAMLError) as exc:
        raise StructureError(f"not valid {p.suffix.lstrip('.').upper() or 'YAML'}: {exc}", rule="format", source=src) from None
    return structure_from_dict(data, source=src, default_name=p.stem)


def _ned(value: Any, what: str, src: str | None, brick: int | None = None) -> Ned:
    if not (isinstance(value, (list, tuple)) and len(value) == 3):
        raise StructureError(f"{what} must be [north_m, east_m, down_m]", rule="format", brick=brick, source=src)
    try:
        return Ned(*(float(v) for v in value))
    except (TypeError, ValueError):
        raise StructureError(f"{what} must hold numbers", rule="format", brick=brick, source=src) from None


def _type(name: Any, src: str | None, brick: int | None) -> BrickType:
    try:
        return BrickType.parse(str(name))
    except KeyError:
        known = ", ".join(t.name.lower() for t in BrickType)
        raise StructureError(f"unknown brick type {name!r} (known: {known})", rule="unknown-type", brick=brick, source=src) from None


def structure_from_dict(data: Any, *, source: str | None = None, default_name: str = "structure") -> Structure:
    """Build a structure from the parsed file contents (see the module docstring)."""
    src = source
    if not isinstance(data, dict):
        raise StructureError("top level must be a mapping", rule="format", source=src)
    known = {"name", "gripper_length_m", "rows_across_segments", "origin", "stock", "segments", "rows", "bricks",
             "dependencies"}
    unknown = set(data) - known
    if unknown:
        raise StructureError(f"unknown key(s) {sorted(unknown)}; known: {sorted(known)}", rule="format", source=src)
    if "stock" not in data:
        raise StructureError("missing 'stock'", rule="format", source=src)
    stock = _ned(data["stock"], "stock", src)
    segments: list[Segment] = []
    safe: dict[int, Ned] = {}
    for i, s in enumerate(data.get("segments") or []):
        if not isinstance(s, dict):
            raise StructureError(f"segment #{i + 1} must be a mapping", rule="format", source=src)
        try:
            sid = int(s["id"])
            seg = Segment(sid, _ned(s["origin"], f"segment {sid} origin", src), math.radians(float(s.get("heading_deg", 0.0))), float(s["length_m"]))
        except KeyError as exc:
            raise StructureError(f"segment #{i + 1} is missing {exc}", rule="format", source=src) from None
        except (TypeError, ValueError) as exc:
            raise StructureError(f"segment #{i + 1}: {exc}", rule="format", source=src) from None
        segments.append(seg)
        if "safe_point" in s:
            safe[sid] = _ned(s["safe_point"], f"segment {sid} safe_point", src)
    if not segments:
        raise StructureError("no segments", rule="format", source=src)
    bricks: list[tuple[int, BrickType, int, int, float]] = []
    explicit = data.get("bricks") or []
    used = set()
    for b in explicit:
        try:
            used.add(int(b["id"]))
        except (KeyError, TypeError, ValueError):
            pass
    next_id = 1
    for r in data.get("rows") or []:
        try:
            seg, layer, start, types = int(r["segment"]), int(r["layer"]), float(r.get("start_m", 0.0)), r["types"]
        except (KeyError, TypeError, ValueError) as exc:
            raise StructureError(f"bad row {r!r}: {exc}", rule="format", source=src) from None
        while next_id in used:
            next_id += 1
        if not isinstance(types, list):
            raise StructureError(f"row 'types' must be a list of brick types, got {types!r}", rule="format", source=src)
        row_types = []
        for t in types:
            row_types.append(_type(t, src, None))
        expanded = rows_to_bricks([(seg, layer, start, row_types)], first_id=next_id)
        for e in expanded:
            if e[0] in used:
                raise StructureError("duplicate brick id (from a row)", rule="duplicate-id", brick=e[0], source=src)
            used.add(e[0])
        bricks.extend(expanded)
        next_id = expanded[-1][0] + 1 if expanded else next_id
    for i, b in enumerate(explicit):
        if not isinstance(b, dict):
            raise StructureError(f"brick #{i + 1} must be a mapping", rule="format", source=src)
        bid = b.get("id")
        try:
            bid = int(bid)
            bricks.append((bid, _type(b["type"], src, bid), int(b["segment"]), int(b["layer"]), float(b["start_m"])))
        except StructureError:
            raise
        except (KeyError, TypeError, ValueError) as exc:
            raise StructureError(f"brick #{i + 1} is missing or has a bad {exc}", rule="format", brick=bid if isinstance(bid, int) else None, source=src) from None
    try:
        gripper = float(data.get("gripper_length_m", 0.30))
    except (TypeError, ValueError):
        raise StructureError(f"gripper_length_m must be a number, got {data.get('gripper_length_m')!r}", rule="format",
                             source=src) from None
    across = data.get("rows_across_segments", True)
    if not isinstance(across, bool):
        raise StructureError(f"rows_across_segments must be true or false, got {across!r}", rule="format", source=src)
    struct = Structure.build(
        str(data.get("name", default_name)), segments, bricks, stock=stock, safe_points=safe,
        gripper_length_m=gripper, source=src, rows_across_segments=across,
        geo_origin=None if data.get("origin") is None else tuple(_ned(data["origin"], "origin", src).as_tuple()),
        extra_dependencies=_pairs(data.get("dependencies") or [], src),
    )
    # The assembly graph must be acyclic; checked here so a bad file fails when read.
    from planner.assembly_graph import AssemblyGraph

    AssemblyGraph(struct, source=src)
    return struct


def _pairs(value: Any, src: str | None) -> list[tuple[int, int]]:
    out = []
    for d in value:
        try:
            i, j = d
            out.append((int(i), int(j)))
        except (TypeError, ValueError):
            raise StructureError(f"dependency {d!r} must be a pair [i, j] of brick ids", rule="format", source=src) from None
    return out


def structure_to_dict(structure: Structure) -> dict[str, Any]:
    """The file representation of ``structure`` (round-trips through :func:`structure_from_dict`)."""
    return {
        "name": structure.name,
        "gripper_length_m": structure.gripper_length_m,
        "rows_across_segments": structure.rows_across_segments,
        **({"origin": list(structure.geo_origin)} if structure.geo_origin is not None else {}),
        "stock": list(structure.stock.as_tuple()),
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

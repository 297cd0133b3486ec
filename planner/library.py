"""Built-in structures, the parametric wall generator, and :func:`load_structure`.

Built-ins:

``icuas2020``
    The L-shaped wall of Umili et al. (ICUAS 2020), Fig. 1. The figure is not in our copy of
    the paper, so this is a reconstruction (see the README): two legs at a right angle, 2.4 m
    east and 2.0 m north, a butt corner, three layers each one row round the corner (small
    bricks, then long ones bridging them, then small again), 23 bricks, one connected graph,
    stock 8 m south of the first leg.
``icuas2020-split``
    skymason 0.1's reconstruction, kept for comparison: two legs built as independent walls
    (two graph components), 26 bricks.
``mbzirc2020``
    The MBZIRC 2020 Challenge 2 UAV wall: four 4.0 m segments on 1.7 m supports laid out as
    a zig-zag, two layers; segments 1-3 hold 4 red, 2 green and 1 blue brick per layer
    (3.6 m), segment 4 two orange bricks per layer; 46 bricks.

Generated walls: ``gen:segments=S,layers=L,length=M,seed=K[,mix=red:1/green:1/...]`` (see
:func:`generate_wall`), up to tens of thousands of bricks.
"""

from __future__ import annotations

import math
import random
from collections.abc import Mapping
from pathlib import Path

from skymason.planner import limits
from skymason.planner.errors import StructureError
from skymason.planner.geometry import Ned
from skymason.planner.brick_rows import rows_to_bricks
from skymason.planner.structure import BrickType, Segment, Structure

__all__ = ["BUILTINS", "icuas2020", "icuas2020_split", "mbzirc2020", "generate_wall", "load_structure", "rows_to_bricks"]

R, G, B, O = BrickType.RED, BrickType.GREEN, BrickType.BLUE, BrickType.ORANGE


ICUAS2020_ROWS = (("GRGRG", "RRGRR"), ("BB", "O"), ("GRGRG", "RRGRR"))
"""The rows of :func:`icuas2020`, bottom first: (leg 1, leg 2), R/G/B/O = red/green/blue/orange."""


def icuas2020() -> Structure:
    """The paper's L-shaped wall (reconstruction of Fig. 1, see the README): 23 bricks, 3 layers,
    every layer one row round the corner, one connected assembly graph.

    Leg 1 runs 2.4 m east from the origin; leg 2 runs 1.8 m north from the corner, its first
    brick against the side of leg 1's last one (a butt corner: the outer faces are flush, 2.4 m
    by 2.0 m). Bottom and top rows are small bricks (red 0.30 m, green 0.60 m), the middle row
    two blues (1.20 m) and an orange (1.80 m) bridging them, joints staggered between layers.
    """
    east = math.pi / 2
    segments = [Segment(1, Ned(0.0, 0.0, 0.0), east, 2.4), Segment(2, Ned(0.1, 2.3, 0.0), 0.0, 1.8)]
    kinds = {"R": R, "G": G, "B": B, "O": O}
    rows = [(seg, layer, 0.0, [kinds[c] for c in leg])
            for layer, legs in enumerate(ICUAS2020_ROWS) for seg, leg in zip((1, 2), legs)]
    return Structure.build("icuas2020", segments, rows_to_bricks(rows), stock=Ned(-8.0, 1.2, 0.0))


def icuas2020_split() -> Structure:
    """skymason 0.1's reconstruction of the paper's wall, kept for comparison: two legs (3.6 m
    east, 2.4 m north) built as two walls of their own (``rows_across_segments=False``), so
    its assembly graph has two components; 26 bricks, 3 layers."""
    east = math.pi / 2
    segments = [
        Segment(1, Ned(0.0, 0.0, 0.0), east, 3.6),
        # Runs north from the east end of segment 1, starting just past its 0.2 m thickness.
        Segment(2, Ned(0.1, 3.5, 0.0), 0.0, 2.4),
    ]
    rows = [
        (1, 0, 0.0, [G, B, B, G]),
        (1, 1, 0.0, [R, B, G, B, R]),
        (1, 2, 0.0, [G, B, B, G]),
        (2, 0, 0.0, [R, G, G, G, R]),
        (2, 1, 0.0, [G, B, G]),
        (2, 2, 0.0, [R, G, G, G, R]),
    ]
    return Structure.build("icuas2020-split", segments, rows_to_bricks(rows), stock=Ned(-8.0, 1.8, 0.0),
                           rows_across_segments=False)


def mbzirc2020() -> Structure:
    """The MBZIRC 2020 Challenge 2 UAV wall (46 bricks on 1.7 m supports, zig-zag)."""
    support = -1.7
    segments = []
    pos = Ned(0.0, 0.0, support)
    for i in range(4):
        heading = math.radians(60.0 if i % 2 == 0 else 120.0)
        seg = Segment(i + 1, pos, heading, 4.0)
        segments.append(seg)
        pos = seg.point_at(4.0 + 0.5)  # 0.5 m gap between the supports
    small = [[R, R, G, B, G, R, R], [G, R, R, B, R, R, G]]
    rows = []
    for seg_id in (1, 2, 3):
        for layer in (0, 1):
            rows.append((seg_id, layer, 0.2, small[layer]))
    for layer in (0, 1):
        rows.append((4, layer, 0.2, [O, O]))
    return Structure.build("mbzirc2020", segments, rows_to_bricks(rows), stock=Ned(-8.0, 7.0, 0.0))


def _parse_mix(mix: str | Mapping[str, float] | None) -> dict[BrickType, float]:
    if mix is None:
        return {R: 1.0, G: 1.0, B: 1.0, O: 0.5}
    if isinstance(mix, str):
        items: dict[str, float] = {}
        for part in mix.split("/"):
            name, _, w = part.partition(":")
            if name in items:
                raise StructureError(f"brick type {limits.short(name)} appears twice in mix", rule="format")
            try:
                items[name] = float(w or 1.0)
            except ValueError:
                raise StructureError(f"mix weight {limits.short(w)} of {limits.short(name)} is not a number",
                                     rule="format") from None
        mix = items
    out = {}
    for name, weight in mix.items():
        try:
            t = BrickType.parse(str(name))
        except KeyError:
            raise StructureError(f"unknown brick type {limits.short(name)} in mix", rule="unknown-type") from None
        if t in out:
            raise StructureError(f"brick type {t.name.lower()} appears twice in mix", rule="format")
        v = limits.check_number(weight, 0.0, limits.MAX_MIX_WEIGHT)
        if v is None:
            raise StructureError(f"mix weight of {t.name.lower()} must be a number 0..{limits.MAX_MIX_WEIGHT:g}, "
                                 f"got {limits.short(weight)}", rule="format")
        out[t] = v
    if not out or all(w <= 0 for w in out.values()):
        raise StructureError("brick mix has no positive weight", rule="format")
    return out


def generate_wall(
    segments: int = 3,
    layers: int = 4,
    segment_length_m: float = 4.0,
    mix: str | Mapping[str, float] | None = None,
    seed: int = 0,
    *,
    zigzag: bool = False,
    gap_m: float = 0.5,
) -> Structure:
    """A random wall: ``segments`` straight segments of ``segment_length_m`` metres, each with
    ``layers`` full rows filled by bricks drawn from ``mix`` (type name -> weight).

    Every row spans the same extent (the longest multiple of 0.3 m that fits), so every
    brick is fully supported. Segments are laid end to end eastwards (or as a zig-zag),
    ``gap_m`` apart. Same arguments, same wall.

    >>> w = generate_wall(segments=2, layers=3, seed=1)
    >>> len({b.layer for b in w.bricks}), len(w.segments)
    (3, 2)
    """
    if limits.check_whole(segments, 1, limits.MAX_SEGMENTS) is None:
        raise StructureError(f"segments must be 1..{limits.MAX_SEGMENTS:,}, got {limits.short(segments)}", rule="format")
    if limits.check_whole(layers, 1, limits.MAX_LAYER + 1) is None:
        raise StructureError(f"layers must be 1..{limits.MAX_LAYER + 1:,}, got {limits.short(layers)}", rule="format")
    if limits.check_number(segment_length_m, 0.3, limits.MAX_COORD_M) is None:
        raise StructureError(f"length must be a finite number 0.3..{limits.MAX_COORD_M:,.0f} m, got "
                             f"{limits.short(segment_length_m)}", rule="format")
    if limits.check_number(gap_m, 0.0, limits.MAX_COORD_M) is None:
        raise StructureError(f"gap must be a finite number 0..{limits.MAX_COORD_M:,.0f} m, got {limits.short(gap_m)}",
                             rule="format")
    if segments * (segment_length_m + gap_m) > limits.MAX_COORD_M:
        raise StructureError(f"{segments} segments of {segment_length_m:g} m reach beyond {limits.MAX_COORD_M:,.0f} m "
                             f"of the origin", rule="limit")
    rng = random.Random(seed)
    weights = _parse_mix(mix)
    slots = segments * layers * int(segment_length_m / 0.3 + 1e-9)
    if slots > MAX_GENERATED_SLOTS:
        raise StructureError(
            f"a wall of {segments} segments x {layers} layers x {segment_length_m:g} m has room for up to {slots:,} bricks; "
            f"the generator stops at {MAX_GENERATED_SLOTS:,} red-brick slots", rule="format")
    units = {t: round(t.length_m / 0.3) for t in weights}
    row_units = int(segment_length_m / 0.3 + 1e-9)
    offset = (segment_length_m - row_units * 0.3) / 2.0
    segs = []
    pos = Ned(0.0, 0.0, 0.0)
    for i in range(segments):
        heading = math.radians(90.0 if not zigzag else (60.0 if i % 2 == 0 else 120.0))
        seg = Segment(i + 1, pos, heading, segment_length_m)
        segs.append(seg)
        pos = seg.point_at(segment_length_m + gap_m)
    types = list(weights)
    w = [weights[t] for t in types]
    rows = []
    count = 0
    for seg in segs:
        for layer in range(layers):
            left = row_units
            row: list[BrickType] = []
            while left > 0:
                fits = [(t, wt) for t, wt in zip(types, w) if units[t] <= left and wt > 0]
                if not fits:
                    row.append(R)  # 0.3 m always fits the remainder
                    left -= 1
                    continue
                t = rng.choices([f[0] for f in fits], [f[1] for f in fits])[0]
                row.append(t)
                left -= units[t]
            rows.append((seg.id, layer, round(offset, 6), row))
            count += len(row)
            if count > limits.MAX_BRICKS:
                raise StructureError(f"the wall has more than {limits.MAX_BRICKS:,} bricks (the limit of a structure)",
                                     rule="limit")
    mid = Ned(
        (segs[0].origin.north_m + pos.north_m) / 2.0,
        (segs[0].origin.east_m + pos.east_m) / 2.0,
        0.0,
    )
    stock = Ned(mid.north_m - 8.0, mid.east_m, 0.0)
    name = f"gen:segments={segments},layers={layers},length={segment_length_m:g},seed={seed}"
    return Structure.build(name, segs, rows_to_bricks(rows), stock=stock)


BUILTINS = {"icuas2020": icuas2020, "icuas2020-split": icuas2020_split, "mbzirc2020": mbzirc2020}

MAX_GENERATED_SLOTS = 1_000_000
"""Largest generated wall, counted in 0.30 m slots (a few hundred thousand mixed bricks)."""


def _parse_gen(spec: str) -> Structure:
    args: dict[str, str] = {}
    body = spec[len("gen:"):]
    for part in filter(None, body.split(",")):
        k, sep, v = part.partition("=")
        if not sep:
            raise StructureError(f"bad generator option {limits.short(part)} (expected key=value)", rule="format",
                                 source=spec)
        if k.strip() in args:
            raise StructureError(f"generator option {limits.short(k.strip())} given twice", rule="format", source=spec)
        args[k.strip()] = v.strip()
    known = {"segments", "layers", "length", "seed", "mix", "zigzag"}
    unknown = set(args) - known
    if unknown:
        raise StructureError(f"unknown generator option(s) {limits.short(sorted(unknown))}; known: {sorted(known)}",
                             rule="format", source=spec)
    zigzag = args.get("zigzag", "false").lower()
    if zigzag not in ("1", "true", "yes", "0", "false", "no"):
        raise StructureError(f"zigzag must be true or false (1/0, yes/no), got {limits.short(zigzag)}", rule="format",
                             source=spec)
    values: dict[str, int | float] = {}
    for key, kind, default in (("segments", int, 3), ("layers", int, 4), ("length", float, 4.0), ("seed", int, 0)):
        try:
            values[key] = kind(args.get(key, default))
        except ValueError:
            raise StructureError(f"{key} must be {'a whole number' if kind is int else 'a number'}, got "
                                 f"{limits.short(args[key])}", rule="format", source=spec) from None
    try:
        return generate_wall(
            segments=int(values["segments"]), layers=int(values["layers"]), segment_length_m=float(values["length"]),
            mix=args.get("mix"), seed=int(values["seed"]), zigzag=zigzag in ("1", "true", "yes"),
        )
    except StructureError as exc:
        if exc.source is not None:
            raise
        raise StructureError(exc.detail, rule=exc.rule, brick=exc.brick, source=spec) from None


def load_structure(spec: str | Path) -> Structure:
    """A structure from a built-in name, a ``gen:...`` spec, or a YAML/TOML file path.

    Raises :class:`StructureError` with the brick and the rule on an invalid structure.
    """
    s = str(spec)
    if s in BUILTINS:
        return BUILTINS[s]()
    if len(s) > limits.MAX_SPEC_CHARS:
        raise StructureError(f"structure spec or path of {len(s):,} characters; at most {limits.MAX_SPEC_CHARS:,}",
                             rule="limit", source=limits.short(s, 40))
    if s.startswith("gen:"):
        return _parse_gen(s)
    path = Path(s)
    try:
        is_file = path.suffix.lower() in (".yaml", ".yml", ".toml", ".json") or path.exists()
    except (OSError, ValueError):  # a NUL byte, a name too long for the file system...
        is_file = True  # read_structure_file says what is wrong with it
    if is_file:
        from skymason.planner.structure_file import read_structure_file

        return read_structure_file(path)
    raise StructureError(
        f"unknown structure {limits.short(s)}: use one of {sorted(BUILTINS)}, 'gen:segments=..,layers=..', or a "
        f".yaml/.json/.toml file", rule="unknown-structure",
    )

"""Bricks, wall segments and structures.

A *structure* is a set of straight wall *segments*; each segment holds rows (*layers*) of
bricks laid along it. A brick is described by its segment, its layer (0 = the bottom row,
lying on the ground or on the segment's support) and the distance ``start_m`` from the
segment origin to the brick's start. Its world pose follows from the segment geometry.

Frames and units: the local NED frame of :mod:`skymason.planner.geometry`, metres and radians. A
segment's ``origin`` is the point at the base of the wall (on top of its support, if any)
where the segment starts; the segment runs along ``heading_rad`` (0 = north, pi/2 = east).
"""

from __future__ import annotations

import bisect
import enum
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from skymason.planner.contacts import EPS_M, BrickShape, Contacts, Footprint, find_contacts
from skymason.planner.errors import StructureError
from skymason.planner import limits
from skymason.planner.geometry import Ned, Pose

__all__ = ["BrickType", "Brick", "Segment", "Structure", "BRICK_HEIGHT_M", "BRICK_WIDTH_M", "EPS_M", "height_step_layers"]

BRICK_HEIGHT_M = 0.20
"""Height of every brick (MBZIRC 2020 section: 0.20 x 0.20 m)."""
BRICK_WIDTH_M = 0.20
"""Width (wall thickness) of every brick, metres."""


class BrickType(enum.Enum):
    """The four MBZIRC 2020 brick types; the value is the brick length in metres."""

    RED = 0.30
    GREEN = 0.60
    BLUE = 1.20
    ORANGE = 1.80

    @property
    def length_m(self) -> float:
        return self.value

    @classmethod
    def parse(cls, name: str) -> BrickType:
        """The type named ``name`` (case-insensitive), or :class:`KeyError`."""
        try:
            return cls[name.strip().upper()]
        except KeyError:
            raise KeyError(name) from None


@dataclass(frozen=True, slots=True)
class Segment:
    """A straight wall segment.

    ``origin`` is the base point where the segment starts (local NED metres; its ``down_m``
    is the height of the base, e.g. -1.7 for a 1.7 m support), ``heading_rad`` the direction
    the segment runs in (0 = north, clockwise), ``length_m`` its length.
    """

    id: int
    origin: Ned
    heading_rad: float
    length_m: float

    def point_at(self, along_m: float, height_m: float = 0.0) -> Ned:
        """The point ``along_m`` metres along the segment, ``height_m`` above its base."""
        return Ned(
            self.origin.north_m + along_m * math.cos(self.heading_rad),
            self.origin.east_m + along_m * math.sin(self.heading_rad),
            self.origin.down_m - height_m,
        )

    @property
    def midpoint(self) -> Ned:
        """The base midpoint of the segment."""
        return self.point_at(self.length_m / 2.0)

    def footprint(self, start_m: float, length_m: float, width_m: float = BRICK_WIDTH_M) -> Footprint:
        """The rectangle (seen from above) of a brick spanning ``start_m`` .. ``start_m +
        length_m`` along this segment."""
        return Footprint.of_span(self.origin.north_m, self.origin.east_m, math.cos(self.heading_rad),
                                 math.sin(self.heading_rad), start_m, length_m, width_m)


@dataclass(frozen=True, slots=True)
class Brick:
    """One brick of a structure.

    ``start_m``/``end_m`` are measured along the segment from its origin (metres),
    ``layer`` counts rows from the base (0 = bottom), ``pose`` is the brick centre in local
    NED metres with the segment heading as yaw.
    """

    id: int
    type: BrickType
    segment: int
    layer: int
    start_m: float
    pose: Pose

    @property
    def length_m(self) -> float:
        return self.type.length_m

    @property
    def end_m(self) -> float:
        return self.start_m + self.type.length_m

    @property
    def centre_m(self) -> float:
        """Distance along the segment to the brick centre, metres."""
        return self.start_m + self.type.length_m / 2.0

    @property
    def bottom_m(self) -> float:
        """Height of the brick's underside above its segment base, metres."""
        return self.layer * BRICK_HEIGHT_M

    @property
    def top_m(self) -> float:
        """Height of the brick's top above its segment base, metres."""
        return (self.layer + 1) * BRICK_HEIGHT_M


@dataclass(frozen=True)
class Structure:
    """A structure to build: segments, bricks, the stock area and per-segment safe points.

    ``stock`` is where UAVs pick bricks (a point on the ground, local NED), ``safe_points``
    maps each segment id to the approach point a UAV flies to before placing on that segment,
    ``gripper_length_m`` is the length of the UAV gripper used by constraint 3 (a brick cannot
    be placed next to a column that is at least this much higher than the brick's top).

    ``rows_across_segments`` (default ``True``): where bricks of two segments touch at the
    same height (a corner, a straight joint), their rows are one row, a brick may rest on
    bricks of several segments (an interlocking corner), and the gripper-length step applies
    across the joint. ``False`` makes every segment a wall of its own, whatever touches
    (skymason 0.1's model, kept for comparisons).

    ``geo_origin`` is the site origin on the Earth, ``(latitude_deg, longitude_deg,
    altitude_m AMSL)`` of the local NED origin, where the structure is surveyed; MAVLink
    vehicles convert every position around it (``None``: the first vehicle's home).
    ``pads`` are the stock area's pick pads (local NED metres), one per UAV of a deconflicted
    mission (:mod:`skymason.planner.airspace`); empty: a row of them is laid out through ``stock``.
    Build instances with :meth:`Structure.build`, which derives poses and validates.
    """

    name: str
    segments: tuple[Segment, ...]
    bricks: tuple[Brick, ...]
    stock: Ned
    safe_points: Mapping[int, Ned]
    gripper_length_m: float = 0.30
    extra_dependencies: tuple[tuple[int, int], ...] = ()
    rows_across_segments: bool = True
    geo_origin: tuple[float, float, float] | None = None
    pads: tuple[Ned, ...] = ()
    contacts: Contacts = field(default_factory=Contacts, repr=False, compare=False)
    _by_id: dict[int, Brick] = field(default_factory=dict, repr=False, compare=False)
    _segments_by_id: dict[int, Segment] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        self._by_id.update({b.id: b for b in self.bricks})
        self._segments_by_id.update({s.id: s for s in self.segments})

    # -- construction -------------------------------------------------------------------
    @classmethod
    def build(
        cls,
        name: str,
        segments: Iterable[Segment],
        bricks: Iterable[tuple[int, BrickType, int, int, float]],
        *,
        stock: Ned,
        safe_points: Mapping[int, Ned] | None = None,
        gripper_length_m: float = 0.30,
        safe_point_offset_m: float = 2.0,
        extra_dependencies: Iterable[tuple[int, int]] = (),
        rows_across_segments: bool = True,
        geo_origin: tuple[float, float, float] | None = None,
        pads: Iterable[Ned] = (),
        source: str | None = None,
    ) -> Structure:
        """Build and validate a structure.

        ``bricks`` yields ``(id, type, segment_id, layer, start_m)`` tuples; the poses are
        derived from the segments. Missing safe points are placed ``safe_point_offset_m``
        metres from the segment midpoint, on the side facing the stock, 1 m above the wall.
        ``extra_dependencies`` are expert-given edges ``(i, j)``: brick i must come after j.
        Raises :class:`StructureError` naming the brick and the rule on any inconsistency.
        """
        segs = tuple(segments)
        seg_ids = [s.id for s in segs]
        if len(set(seg_ids)) != len(seg_ids):
            raise StructureError("segment ids must be unique", rule="duplicate-segment", source=source)
        if not segs:
            raise StructureError("a structure needs at least one segment", rule="format", source=source)
        if len(segs) > limits.MAX_SEGMENTS:
            raise StructureError(f"{len(segs):,} segments; at most {limits.MAX_SEGMENTS:,}", rule="limit", source=source)
        far = limits.MAX_COORD_M
        for s in segs:
            vals = (s.length_m, s.heading_rad, *s.origin.as_tuple())
            if not all(math.isfinite(v) for v in vals):
                raise StructureError(f"segment {s.id} has a non-finite origin, heading or length", rule="format", source=source)
            if s.length_m <= 0:
                raise StructureError(f"segment {s.id} has non-positive length", rule="format", source=source)
            if max(abs(v) for v in (s.length_m, *s.origin.as_tuple())) > far:
                raise StructureError(f"segment {s.id}: origin and length must be within {far:,.0f} m", rule="limit",
                                     source=source)
        if not all(math.isfinite(v) for v in stock.as_tuple()):
            raise StructureError("the stock point must be finite", rule="format", source=source)
        if max(abs(v) for v in stock.as_tuple()) > far:
            raise StructureError(f"the stock point must be within {far:,.0f} m of the origin", rule="limit", source=source)
        for sid, p in (safe_points or {}).items():
            if not all(math.isfinite(v) and abs(v) <= far for v in p.as_tuple()):
                raise StructureError(f"segment {sid}: safe point must be finite, within {far:,.0f} m", rule="limit",
                                     source=source)
        by_seg = {s.id: s for s in segs}
        if not (math.isfinite(gripper_length_m) and 0 < gripper_length_m <= limits.MAX_GRIPPER_M):
            raise StructureError(f"gripper_length_m must be a positive number, at most {limits.MAX_GRIPPER_M:g} m",
                                 rule="format", source=source)
        bricks = list(bricks)
        if len(bricks) > limits.MAX_BRICKS:
            raise StructureError(f"{len(bricks):,} bricks; at most {limits.MAX_BRICKS:,}", rule="limit", source=source)
        built: list[Brick] = []
        seen: set[int] = set()
        for bid, btype, seg_id, layer, start in bricks:
            if bid in seen:
                raise StructureError("duplicate brick id", rule="duplicate-id", brick=bid, source=source)
            seen.add(bid)
            seg = by_seg.get(seg_id)
            if seg is None:
                raise StructureError(f"unknown segment {seg_id}", rule="unknown-segment", brick=bid, source=source)
            if not 0 <= layer <= limits.MAX_LAYER:
                raise StructureError(f"layer must be 0..{limits.MAX_LAYER}", rule="format", brick=bid, source=source)
            if not math.isfinite(start):
                raise StructureError("start_m must be a finite number", rule="format", brick=bid, source=source)
            end = start + btype.length_m
            if start < -EPS_M or end > seg.length_m + EPS_M:
                raise StructureError(
                    f"spans {start:.3f}-{end:.3f} m but segment {seg_id} is {seg.length_m:.3f} m long",
                    rule="outside-segment", brick=bid, source=source,
                )
            c = seg.point_at(start + btype.length_m / 2.0, (layer + 0.5) * BRICK_HEIGHT_M)
            built.append(Brick(bid, btype, seg_id, layer, float(start), Pose(c.north_m, c.east_m, c.down_m, seg.heading_rad)))
        if not built:
            raise StructureError("a structure needs at least one brick", rule="format", source=source)
        k = height_step_layers(gripper_length_m)
        contacts = find_contacts([_shape(b, by_seg[b.segment]) for b in built], step_layers=(k,), source=source)
        if not rows_across_segments:
            contacts = Contacts()  # overlaps were checked; nothing else crosses a segment boundary
        _check_rows(built, contacts, source)
        sp = dict(safe_points or {})
        top: dict[int, int] = {}
        for b in built:
            top[b.segment] = max(top.get(b.segment, -1), b.layer)
        for s in segs:
            if s.id not in sp:
                sp[s.id] = _default_safe_point(s, top.get(s.id), stock, safe_point_offset_m)
        extra = tuple((int(i), int(j)) for i, j in extra_dependencies)
        if len(extra) > limits.MAX_DEPENDENCIES:
            raise StructureError(f"{len(extra):,} dependencies; at most {limits.MAX_DEPENDENCIES:,}", rule="limit",
                                 source=source)
        for i, j in extra:
            for x in (i, j):
                if x not in seen:
                    raise StructureError(f"dependency ({i}, {j}) names an unknown brick", rule="unknown-brick", brick=x, source=source)
        if geo_origin is not None:
            lat, lon, alt = (float(v) for v in geo_origin)
            problem = limits.check_geo(lat, lon, alt)
            if problem is not None:
                raise StructureError(f"origin must be [latitude_deg, longitude_deg, altitude_m]: {problem}",
                                     rule="format", source=source)
            geo_origin = (lat, lon, alt)
        pad_points = tuple(pads)
        if len(pad_points) > limits.MAX_PADS:
            raise StructureError(f"{len(pad_points):,} pick pads; at most {limits.MAX_PADS:,}", rule="limit", source=source)
        for k, p in enumerate(pad_points, 1):
            if max(abs(v) for v in p.as_tuple()) > far:
                raise StructureError(f"pick pad {k} must be within {far:,.0f} m of the origin", rule="limit", source=source)
        return cls(name, segs, tuple(built), stock, sp, gripper_length_m, extra, bool(rows_across_segments), geo_origin,
                   pad_points, contacts)

    # -- queries ------------------------------------------------------------------------
    def brick(self, brick_id: int) -> Brick:
        """The brick with id ``brick_id`` (KeyError if unknown)."""
        return self._by_id[brick_id]

    def segment(self, segment_id: int) -> Segment:
        return self._segments_by_id[segment_id]

    def contacts_for(self, step_layers: int) -> Contacts:
        """The cross-segment contacts with ``step`` contacts ``step_layers`` heights apart
        (recomputed only if the structure's own gripper gives another k)."""
        if not self.rows_across_segments:
            return self.contacts
        if step_layers in self.contacts.step_layers:
            return self.contacts
        return find_contacts([_shape(b, self.segment(b.segment)) for b in self.bricks], step_layers=(step_layers,))

    def safe_point(self, brick: Brick) -> Ned:
        """The approach point for placing ``brick`` (its segment's safe point)."""
        return self.safe_points[brick.segment]

    @property
    def base_middle(self) -> Ned:
        """The middle point of the wall's base, on the wall: half-way along its length, the
        segments taken in id order (for an L, on the longer leg; for a straight wall, its
        centre). The reference point of heuristics h1-h3."""
        segs = sorted(self.segments, key=lambda s: s.id)
        half = sum(s.length_m for s in segs) / 2.0
        for s in segs:
            if half <= s.length_m + EPS_M:
                return s.point_at(min(half, s.length_m))
            half -= s.length_m
        return segs[-1].point_at(segs[-1].length_m)

    def __len__(self) -> int:
        return len(self.bricks)


def height_step_layers(gripper_length_m: float) -> int:
    """k = ceil(g / h): a step of k brick heights next to a brick is too deep for a gripper of
    length g to reach it (constraint 3)."""
    return max(1, math.ceil(gripper_length_m / BRICK_HEIGHT_M - 1e-9))


def _shape(b: Brick, seg: Segment) -> BrickShape:
    return BrickShape(b.id, b.segment, -seg.origin.down_m + b.bottom_m, BRICK_HEIGHT_M, seg.footprint(b.start_m, b.length_m))


MAX_BRICK_LENGTH_M = max(t.length_m for t in BrickType)


def near_in_row(row: list[Brick], starts: list[float], lo_m: float, hi_m: float) -> list[Brick]:
    """The bricks of ``row`` (sorted by start; ``starts`` their start_m) that may reach into
    ``lo_m .. hi_m``, in row order: found by bisection, so a long row costs O(log n) per query
    instead of a scan (every brick is at most ``MAX_BRICK_LENGTH_M`` long). Callers test the
    exact overlap."""
    i = bisect.bisect_left(starts, lo_m - MAX_BRICK_LENGTH_M - 2 * EPS_M)
    j = bisect.bisect_right(starts, hi_m + 2 * EPS_M)
    return row[i:j]


def _check_rows(bricks: list[Brick], contacts: Contacts, source: str | None) -> None:
    """Overlap and support checks (constraint 1 as a static property of the design): every
    brick above layer 0 stands, over its whole length, on bricks of the layer below of its
    own segment or, across a joint, of another segment."""
    rows: dict[tuple[int, int], list[Brick]] = {}
    for b in bricks:
        rows.setdefault((b.segment, b.layer), []).append(b)
    for row in rows.values():
        row.sort(key=lambda b: (b.start_m, b.id))
        for a, b in zip(row, row[1:]):
            if b.start_m < a.end_m - EPS_M:
                raise StructureError(
                    f"overlaps brick {a.id} in segment {b.segment}, layer {b.layer}",
                    rule="overlap", brick=b.id, source=source,
                )
    starts = {key: [b.start_m for b in row] for key, row in rows.items()}
    for (seg, layer), row in rows.items():
        if layer == 0:
            continue
        below = rows.get((seg, layer - 1), [])
        below_starts = starts.get((seg, layer - 1), [])
        for b in row:
            spans = [(s.start_m, s.end_m) for s in near_in_row(below, below_starts, b.start_m, b.end_m)
                     if s.end_m > b.start_m + EPS_M and s.start_m < b.end_m - EPS_M]
            spans += [(b.start_m + lo, b.start_m + hi) for _, (lo, hi) in contacts.rests_on.get(b.id, ()) if hi > lo]
            covered = b.start_m
            for lo, hi in sorted(spans):
                if lo > covered + EPS_M:
                    break
                covered = max(covered, hi)
                if covered >= b.end_m - EPS_M:
                    break
            if covered < b.end_m - EPS_M:
                across = " or another segment's bricks at that height" if contacts.rests_on.get(b.id) else ""
                raise StructureError(
                    f"is not fully supported by layer {layer - 1} of segment {seg}{across} "
                    f"(support ends at {covered:.3f} m, brick spans {b.start_m:.3f}-{b.end_m:.3f} m)",
                    rule="unsupported", brick=b.id, source=source,
                )


def _default_safe_point(seg: Segment, top_layer: int | None, stock: Ned, offset_m: float) -> Ned:
    mid = seg.midpoint
    normal = (-math.sin(seg.heading_rad), math.cos(seg.heading_rad))
    to_stock = (stock.north_m - mid.north_m, stock.east_m - mid.east_m)
    if normal[0] * to_stock[0] + normal[1] * to_stock[1] < 0:
        normal = (-normal[0], -normal[1])
    height = (top_layer + 1) * BRICK_HEIGHT_M if top_layer is not None else 0.0
    return Ned(mid.north_m + offset_m * normal[0], mid.east_m + offset_m * normal[1], mid.down_m - height - 1.0)

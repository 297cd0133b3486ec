"""Where bricks of different segments meet: beside each other, on each other, or in the way.

A structure's segments may share space: the two legs of an L meet at a corner, a straight
wall can be split into segments end to end. Bricks of different segments then *touch*, and
the assembly graph must know it (rows run round the corner, a corner brick rests on bricks of
both legs, the gripper-length step applies across the joint). This module finds those
contacts from the geometry alone, in the horizontal plane of the local NED frame (metres).

A brick's *footprint* is its rectangle seen from above: centre, unit axis along its segment,
half length and half width. Heights are the brick's bottom above the NED origin (metres up,
``-down_m``). Kinds of contact between bricks ``a`` and ``b`` of different segments:

``beside``
    same bottom height, footprints touching (distance <= :data:`EPS_M`) without overlapping;
``rests_on``
    ``a``'s bottom is ``b``'s top and the footprints overlap with positive area; with the
    stretch of ``a`` (metres along its segment) whose whole width stands on ``b``;
``step``
    ``a`` is ``k`` brick heights above ``b`` and the footprints touch or overlap.

Two bricks whose volumes overlap are an error (:class:`~skymason.planner.errors.StructureError`,
rule ``overlap``).

>>> a = Footprint.of_span(0.0, 0.0, 0.0, 1.0, 0.0, 0.6, 0.2)   # east-west, 0-0.6 m
>>> b = Footprint.of_span(0.0, 0.6, 0.0, 1.0, 0.0, 0.3, 0.2)   # next to it, 0.6-0.9 m
>>> a.overlap(b) >= -EPS_M, a.overlap(b) > EPS_M               # touching, not overlapping
(True, False)
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from skymason.planner.errors import StructureError

__all__ = ["Footprint", "BrickShape", "Contacts", "find_contacts", "EPS_M"]

EPS_M = 1e-6
"""Geometric tolerance in metres."""


@dataclass(frozen=True, slots=True)
class Footprint:
    """A rectangle in the horizontal (north, east) plane, metres: centre, unit axis ``u``
    along the brick's length, half length ``hl`` and half width ``hw``."""

    cn: float
    ce: float
    un: float
    ue: float
    hl: float
    hw: float

    @classmethod
    def of_span(cls, north_m: float, east_m: float, un: float, ue: float, along_start_m: float, length_m: float,
                width_m: float) -> Footprint:
        """The footprint of a brick spanning ``length_m`` from ``along_start_m`` metres along
        the axis ``(un, ue)`` through the point ``(north_m, east_m)``."""
        c = along_start_m + length_m / 2.0
        return cls(north_m + c * un, east_m + c * ue, un, ue, length_m / 2.0, width_m / 2.0)

    def _project(self, vn: float, ve: float) -> tuple[float, float]:
        c = self.cn * vn + self.ce * ve
        r = self.hl * abs(self.un * vn + self.ue * ve) + self.hw * abs(-self.ue * vn + self.un * ve)
        return c - r, c + r

    def overlap(self, other: Footprint) -> float:
        """The smallest overlap of the two rectangles' projections over the four separating
        axes, metres: > 0 the interiors overlap, about 0 they touch, < 0 a gap."""
        worst = math.inf
        for vn, ve in ((self.un, self.ue), (-self.ue, self.un), (other.un, other.ue), (-other.ue, other.un)):
            a0, a1 = self._project(vn, ve)
            b0, b1 = other._project(vn, ve)
            worst = min(worst, min(a1, b1) - max(a0, b0))
        return worst

    def stretch_on(self, other: Footprint) -> tuple[float, float] | None:
        """The stretch of this rectangle's length, as offsets from its start in metres, over
        which its whole width lies inside ``other`` (``None`` if none): where it stands on it."""
        lo, hi = 0.0, 2.0 * self.hl
        sn, se = self.cn - self.hl * self.un, self.ce - self.hl * self.ue  # start of the centre line
        for side in (-self.hw, self.hw):  # both long edges: p(t) = start + side * normal + t * u
            pn, pe = sn - side * self.ue, se + side * self.un
            for (vn, ve), half in (((other.un, other.ue), other.hl), ((-other.ue, other.un), other.hw)):
                a0 = (pn - other.cn) * vn + (pe - other.ce) * ve
                a1 = self.un * vn + self.ue * ve
                lim = half + EPS_M
                if abs(a1) < 1e-12:
                    if abs(a0) > lim:
                        return None
                    continue
                t0, t1 = sorted(((-lim - a0) / a1, (lim - a0) / a1))
                lo, hi = max(lo, t0), min(hi, t1)
        return (lo, hi) if hi - lo > EPS_M else None


@dataclass(frozen=True, slots=True)
class BrickShape:
    """What contact finding needs of a brick: id, segment, bottom height above the NED origin
    (metres up), height (metres) and footprint."""

    id: int
    segment: int
    bottom_m: float
    height_m: float
    footprint: Footprint


@dataclass
class Contacts:
    """The contacts between bricks of different segments (see the module docstring)."""

    beside: list[tuple[int, int]] = field(default_factory=list)
    rests_on: dict[int, list[tuple[int, tuple[float, float]]]] = field(default_factory=dict)
    step: list[tuple[int, int, int]] = field(default_factory=list)  # (upper, lower, layers apart)
    step_layers: frozenset[int] = frozenset()  # the height differences ``step`` was searched for


def find_contacts(shapes: Sequence[BrickShape], *, step_layers: Iterable[int] = (), source: str | None = None) -> Contacts:
    """The contacts between bricks of different segments; ``step_layers`` are the height
    differences (in brick heights, >= 1) for which ``step`` contacts are wanted.

    Raises :class:`StructureError` (rule ``overlap``) where two bricks share volume.
    Bricks are bucketed on a 2 m grid (larger than any brick's half diagonal) and by height,
    and only bricks near a cell that holds another segment are compared, so the cost grows
    with the number of bricks near segment joints, not with the size of the wall.
    """
    steps = {k for k in step_layers if k >= 1}
    out = Contacts(step_layers=frozenset(steps))
    if len({s.segment for s in shapes}) < 2:
        return out
    cell = 2.0
    h = shapes[0].height_m
    levels = sorted({0, 1, -1} | steps | {-k for k in steps})
    grid: dict[tuple[int, int, int], list[BrickShape]] = {}
    segs_in: dict[tuple[int, int], set[int]] = {}
    keys: list[tuple[int, int, int]] = []
    for s in shapes:
        key = (math.floor(s.footprint.cn / cell), math.floor(s.footprint.ce / cell), round(s.bottom_m / h))
        keys.append(key)
        grid.setdefault(key, []).append(s)
        segs_in.setdefault(key[:2], set()).add(s.segment)
    around = [(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1)]
    for a, (i, j, lev) in zip(shapes, keys):
        if all(segs_in.get((i + di, j + dj), {a.segment}) <= {a.segment} for di, dj in around):
            continue  # no other segment anywhere near
        for di, dj in around:
            for dl in levels:
                for b in grid.get((i + di, j + dj, lev + dl), ()):
                    if b.segment != a.segment and b.id > a.id:
                        _classify(a, b, steps, out, source)
    for lst in out.rests_on.values():
        lst.sort()
    out.beside.sort()
    out.step.sort()
    return out


def _classify(a: BrickShape, b: BrickShape, steps: set[int], out: Contacts, source: str | None) -> None:
    dz = b.bottom_m - a.bottom_m
    h = a.height_m
    same = abs(dz) <= EPS_M
    stacked = abs(abs(dz) - h) <= EPS_M
    layers = round(abs(dz) / h) if h > 0 else 0
    stepped = layers in steps and abs(abs(dz) - layers * h) <= 1e-6 * max(1, layers)
    crossing = abs(dz) < h - EPS_M  # their volumes share some height
    if not (same or stacked or stepped or crossing):
        return
    ov = a.footprint.overlap(b.footprint)
    if ov < -EPS_M:
        return
    if crossing and ov > EPS_M:
        raise StructureError(f"overlaps brick {a.id} of segment {a.segment} (bricks of two segments share space)",
                             rule="overlap", brick=b.id, source=source)
    if same:
        out.beside.append((a.id, b.id))
        return
    upper, lower = (a, b) if dz < 0 else (b, a)
    if stacked and ov > EPS_M:
        # the stretch whose whole width stands on it; an overlap with none still bears on it
        stretch = upper.footprint.stretch_on(lower.footprint) or (0.0, 0.0)
        out.rests_on.setdefault(upper.id, []).append((lower.id, stretch))
    if stepped:
        out.step.append((upper.id, lower.id, layers))

"""The construction site: the bricks on the structure, the stock and the pick pads.

A :class:`Site` is the ground truth of the construction: which slots of the structure hold a
brick, how many bricks were dropped, where the brick stock is. Whoever decides the gripper
outcomes (:class:`~skymason.worksite.model.WorkSite`: the mock autopilot's built-in site, or the
site process :mod:`skymason.worksite.process` watching any autopilot) holds one ``Site`` for the
whole team, so a brick placed by UAV 2 is seen by UAV 3 at once (through the TUNNEL
site-state protocol, see :mod:`skymason.vehicles.site_protocol`).

Frames and units: local NED metres around the site origin (``down`` negative above ground).
A slot is the centre of the brick that belongs there. Slot *index* ``i`` is the position of the
slot in the sequence given to :class:`Site` (for :func:`site_from_structure`: the order of
``structure.bricks``); the TUNNEL bitmap is indexed by it.

The site does not check structural rules (support, order of layers): that is the planner's
business. It only checks where the gripper is when it lets go (see :mod:`skymason.worksite.model`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from skymason.worksite.errors import SiteError

__all__ = ["SiteSlot", "Site", "Placement", "site_from_structure", "MAX_SLOTS"]

MAX_SLOTS = 65535
MAX_PADS = 1000  # pick pads of one site
"""Most slots a site may have (the TUNNEL header counts slots in a u16)."""


@dataclass(frozen=True, slots=True)
class SiteSlot:
    """Where brick ``brick_id`` goes: its centre in local NED metres (``down_m`` < 0 above ground)."""

    brick_id: int
    north_m: float
    east_m: float
    down_m: float


@dataclass(frozen=True, slots=True)
class Placement:
    """A brick put in its slot: slot index, brick id, the UAV (system id) and sim time in seconds."""

    slot_index: int
    brick_id: int
    uav_id: int
    time_s: float


class Site:
    """Slots of the structure, the stock point and the placed/dropped state.

    ``stock`` is the ``(north_m, east_m, down_m)`` point where bricks are picked (local NED);
    ``pads`` are more pick points of the stock area (a deconflicted mission gives each UAV
    its own): a brick can be grabbed at the stock point and at every pad.
    """

    def __init__(self, slots: Iterable[SiteSlot], stock: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 pads: Iterable[tuple[float, float, float]] = ()):
        self.slots: tuple[SiteSlot, ...] = tuple(slots)
        if len(self.slots) > MAX_SLOTS:
            raise SiteError(f"a site holds at most {MAX_SLOTS} slots, got {len(self.slots)}")
        self._index: dict[int, int] = {}
        for i, s in enumerate(self.slots):
            if s.brick_id in self._index:
                raise SiteError(f"brick id {s.brick_id} appears twice in the site slots (indices {self._index[s.brick_id]} and {i})")
            self._index[s.brick_id] = i
        try:
            n, e, d = (float(v) for v in stock)
        except (TypeError, ValueError):
            raise SiteError(f"stock must be a (north_m, east_m, down_m) triple, got {stock!r}") from None
        self.stock: tuple[float, float, float] = (n, e, d)
        self.pads: tuple[tuple[float, float, float], ...] = ()
        for p in pads:
            try:
                pn, pe, pd = (float(v) for v in p)
            except (TypeError, ValueError):
                raise SiteError(f"a pick pad must be a (north_m, east_m, down_m) triple, got {p!r}") from None
            if not all(math.isfinite(v) for v in (pn, pe, pd)):
                raise SiteError(f"a pick pad must be finite, got {p!r}")
            self.pads += ((pn, pe, pd),)
            if len(self.pads) > MAX_PADS:
                raise SiteError(f"a site has at most {MAX_PADS} pick pads")
        self._placed = bytearray(len(self.slots))
        self.placements: list[Placement] = []
        self.dropped_bricks = 0
        self.version = 0
        """Incremented on every change; lets observers notice updates cheaply."""

    # -- queries ----------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.slots)

    @property
    def brick_ids(self) -> tuple[int, ...]:
        """Brick ids in slot-index order (what :func:`~skymason.vehicles.site_protocol.decode_site_state` needs)."""
        return tuple(s.brick_id for s in self.slots)

    def index_of(self, brick_id: int) -> int:
        """Slot index of ``brick_id``; :class:`SiteError` if the site has no such brick."""
        try:
            return self._index[brick_id]
        except KeyError:
            raise SiteError(f"brick {brick_id} is not part of this site") from None

    def is_filled(self, index: int) -> bool:
        return bool(self._placed[index])

    def placed_indices(self) -> list[int]:
        """Indices of the filled slots, ascending."""
        return [i for i, v in enumerate(self._placed) if v]

    def placed_brick_ids(self) -> frozenset[int]:
        """Ids of the bricks on the structure."""
        return frozenset(self.slots[i].brick_id for i, v in enumerate(self._placed) if v)

    def placed_flags(self) -> bytes:
        """One byte per slot, 1 if filled (cheap snapshot for the encoder)."""
        return bytes(self._placed)

    def match_release(
        self, north_m: float, east_m: float, down_m: float, *, radius_m: float, max_height_m: float, below_slack_m: float
    ) -> int | None:
        """The slot a brick released at the gripper point falls into, or ``None``.

        Candidates are slots whose centre is within ``radius_m`` horizontally and between
        ``-below_slack_m`` and ``max_height_m`` below the gripper (metres); the nearest one in 3-D
        wins (ties: lowest index).
        """
        best: int | None = None
        best_d2 = math.inf
        r2 = radius_m * radius_m
        for i, s in enumerate(self.slots):
            dn = north_m - s.north_m
            de = east_m - s.east_m
            h2 = dn * dn + de * de
            if h2 > r2:
                continue
            height = s.down_m - down_m  # gripper height above the slot centre
            if height < -below_slack_m or height > max_height_m:
                continue
            d2 = h2 + height * height
            if d2 < best_d2:
                best, best_d2 = i, d2
        return best

    # -- changes ----------------------------------------------------------------------
    def fill(self, index: int, *, uav_id: int, time_s: float) -> Placement:
        """Mark slot ``index`` filled by UAV ``uav_id`` at sim time ``time_s``; :class:`SiteError` if already filled."""
        if self._placed[index]:
            raise SiteError(f"slot {index} (brick {self.slots[index].brick_id}) is already filled")
        self._placed[index] = 1
        p = Placement(index, self.slots[index].brick_id, uav_id, time_s)
        self.placements.append(p)
        self.version += 1
        return p

    def record_drop(self) -> None:
        """Count a brick lost off the structure (released nowhere, over a filled slot, or in a crash)."""
        self.dropped_bricks += 1
        self.version += 1

    def __repr__(self) -> str:
        return f"Site({len(self.slots)} slots, {len(self.placements)} placed, {self.dropped_bricks} dropped, stock={self.stock})"


def site_from_structure(structure: Any, pads: Iterable[Any] | None = None) -> Site:
    """Build a :class:`Site` from a ``planner`` structure, by duck typing.

    Uses only ``structure.bricks`` (each with ``.id`` and ``.pose.north_m/.east_m/.down_m``)
    and ``structure.stock`` (``.north_m/.east_m/.down_m``); the pick pads are ``pads`` (points
    with ``.north_m/.east_m/.down_m``), else the structure's ``pads`` if it has any. Slot
    index ``i`` is ``structure.bricks[i]``.
    """
    try:
        slots = [SiteSlot(int(b.id), float(b.pose.north_m), float(b.pose.east_m), float(b.pose.down_m)) for b in structure.bricks]
        st = structure.stock
        stock = (float(st.north_m), float(st.east_m), float(st.down_m))
        pad_points = [(float(p.north_m), float(p.east_m), float(p.down_m))
                      for p in (pads if pads is not None else getattr(structure, "pads", ()))]
    except AttributeError as exc:
        raise SiteError(f"not a structure (needs .bricks[i].id/.pose and .stock): {exc}") from None
    return Site(slots, stock, pad_points)

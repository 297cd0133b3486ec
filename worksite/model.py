"""The work site's model: what a gripper closing or opening does to the bricks (sans-IO).

One model decides every grasp and release, whoever runs it: the mock autopilot's built-in site
(:mod:`skymason.mock_autopilot.gripper` calls it on each DO_GRIPPER) and the site process
(:mod:`skymason.worksite.process`, which calls it when it *observes* a vehicle's gripper servo
move, on any autopilot). No I/O, no clock: it is fed a vehicle's gripper point (local NED metres
about the site origin) and the time, and returns the outcome.

:class:`WorkSite` holds the :class:`~skymason.worksite.site.Site` (slots, stock, pick pads, the
placed bricks), the gripper failure probability ``p`` and a seeded :class:`random.Random` per
vehicle, and each vehicle's carried brick (a vehicle holds at most one). The contract:

=========================================  ====================  ==================  =========
Gripper event (vehicle's gripper point)    Outcome               MAV_RESULT [1]_     Holding
=========================================  ====================  ==================  =========
closes, in the stock zone, draw >= p       ``GRABBED``           ACCEPTED (0)        yes
closes, in the stock zone, draw < p        ``GRAB_FAILED``       FAILED (4)          no
closes outside the stock zone              ``NOTHING_TO_GRAB``   DENIED (2)          no
closes while already holding               ``ALREADY_HOLDING``   ACCEPTED (0)        yes
opens over an empty slot, draw >= p        ``PLACED``            ACCEPTED (0)        no
opens over an empty slot, draw < p         ``RELEASE_FAILED``    FAILED (4)          yes
opens over a filled slot                   ``DROPPED_ON_FILLED`` DENIED (2)          no
opens where no slot matches                ``DROPPED``           DENIED (2)          no
opens while holding nothing                ``NOTHING_HELD``      DENIED (2)          no
=========================================  ====================  ==================  =========

.. [1] what an autopilot whose DO_GRIPPER ACK reports the grasp answers (skymason's mock); a
   real autopilot's ACK says only that the servo moved.

Zones (defaults of :class:`GripperTolerances`):

- *stock zone*: horizontal distance to the stock point, or to one of the site's pick pads,
  <= ``stock_radius_m`` (1.0 m) and the gripper between ``-below_slack_m`` (0.05 m) and
  ``stock_max_height_m`` (0.5 m) above that point.
- *slot match*: a slot matches when its brick centre is within ``slot_radius_m`` (0.3 m)
  horizontally and the gripper is between ``-below_slack_m`` and ``slot_max_height_m`` (0.6 m)
  above that centre; of several matches the nearest in 3-D wins. Support and layer order are
  not checked.

Dropped bricks (``DROPPED*``, and a brick held by a vehicle that crashed, :meth:`WorkSite.lose`)
are counted in :attr:`~skymason.worksite.site.Site.dropped_bricks`. ``ALREADY_HOLDING`` and
``NOTHING_HELD`` do not draw. Every draw comes from the vehicle's own generator, so runs are
reproducible.

Two ways to feed it: :meth:`WorkSite.grab` / :meth:`WorkSite.release` are *commands* (the
mock: each DO_GRIPPER is one, even one that does not move the servo); :meth:`WorkSite.observe`
is an *observation* of the gripper's state (the site process: only a change from open to
closed, or back, is an event).

>>> from skymason.worksite.site import Site, SiteSlot
>>> ws = WorkSite(Site([SiteSlot(7, 0.0, 0.0, -0.1)], stock=(-5.0, 0.0, 0.0)), fail_prob=0.0, seed=1)
>>> ws.observe(1, closed=True, north_m=-5.0, east_m=0.0, down_m=-0.2, time_s=1.0).outcome.name
'GRABBED'
>>> ws.observe(1, closed=True, north_m=0.0, east_m=0.0, down_m=-2.0, time_s=2.0) is None  # no change
True
>>> ws.observe(1, closed=False, north_m=0.0, east_m=0.0, down_m=-0.1, time_s=3.0).outcome.name
'PLACED'
>>> sorted(ws.site.placed_brick_ids())
[7]
"""

from __future__ import annotations

import enum
import math
import random
from dataclasses import dataclass

from skymason.worksite.errors import SiteError
from skymason.worksite.site import Site

__all__ = ["GripperTolerances", "GripperOutcome", "GripperResult", "WorkSite", "vehicle_rng"]

_ACCEPTED, _DENIED, _UNSUPPORTED, _FAILED = 0, 2, 3, 4


@dataclass(frozen=True, slots=True)
class GripperTolerances:
    """Zones of the gripper contract, metres (see the module docstring)."""

    stock_radius_m: float = 1.0
    stock_max_height_m: float = 0.5
    slot_radius_m: float = 0.3
    slot_max_height_m: float = 0.6
    below_slack_m: float = 0.05

    def __post_init__(self) -> None:
        for name in ("stock_radius_m", "stock_max_height_m", "slot_radius_m", "slot_max_height_m", "below_slack_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise SiteError(f"gripper tolerance {name} must be a finite number >= 0, got {v!r}")


class GripperOutcome(enum.Enum):
    """What a gripper event did; ``mav_result`` is the ACK of an autopilot that reports grasps,
    ``holding`` the state after."""

    GRABBED = ("grabbed a brick", _ACCEPTED, True)
    GRAB_FAILED = ("grab failed", _FAILED, False)
    NOTHING_TO_GRAB = ("no brick in reach (not at the stock)", _DENIED, False)
    ALREADY_HOLDING = ("already holding a brick", _ACCEPTED, True)
    PLACED = ("brick placed", _ACCEPTED, False)
    RELEASE_FAILED = ("release failed, brick still held", _FAILED, True)
    DROPPED_ON_FILLED = ("slot already filled, brick dropped", _DENIED, False)
    DROPPED = ("no slot below, brick dropped", _DENIED, False)
    NOTHING_HELD = ("nothing to release", _DENIED, False)
    INVALID_ACTION = ("unknown gripper action", _UNSUPPORTED, False)

    def __init__(self, text: str, mav_result: int, holding: bool):
        self.text = text
        self.mav_result = mav_result
        self.holding = holding


@dataclass(frozen=True, slots=True)
class GripperResult:
    """Outcome of one gripper event; ``slot_index``/``brick_id`` name the slot a release matched."""

    outcome: GripperOutcome
    slot_index: int | None = None
    brick_id: int | None = None

    @property
    def mav_result(self) -> int:
        return self.outcome.mav_result


def vehicle_rng(seed: int | str, uav_id: int) -> random.Random:
    """The gripper generator of UAV ``uav_id`` on a site seeded ``seed`` (the mock autopilot's
    spelling, so the built-in site and the site process draw alike for one seed)."""
    return random.Random(f"mock_autopilot:{seed}:{uav_id}:gripper")


@dataclass(slots=True)
class _Hands:
    fail_prob: float
    rng: random.Random
    holding: bool = False
    closed: bool | None = None  # the gripper's last observed state (observe); None: not seen yet


class WorkSite:
    """The site model (module docstring): ``site``, gripper failure probability ``fail_prob``
    in [0, 1], ``seed`` of the vehicles' generators, the zones ``tolerances``.

    A vehicle is known once :meth:`join` ed, or on its first event (with the site's ``fail_prob``
    and :func:`vehicle_rng` of ``seed``)."""

    def __init__(self, site: Site, *, fail_prob: float = 0.0, seed: int | str = 0,
                 tolerances: GripperTolerances | None = None) -> None:
        _check_p(fail_prob)
        self.site = site
        self.fail_prob = float(fail_prob)
        self.seed = seed
        self.tol = tolerances or GripperTolerances()
        self._hands: dict[int, _Hands] = {}

    # -- vehicles -------------------------------------------------------------------------------
    def join(self, uav_id: int, *, fail_prob: float | None = None, rng: random.Random | None = None) -> None:
        """Know UAV ``uav_id``, with its own failure probability and generator if given."""
        p = self.fail_prob if fail_prob is None else fail_prob
        _check_p(p)
        self._hands[uav_id] = _Hands(float(p), rng if rng is not None else vehicle_rng(self.seed, uav_id))

    def _of(self, uav_id: int) -> _Hands:
        h = self._hands.get(uav_id)
        if h is None:
            self.join(uav_id)
            h = self._hands[uav_id]
        return h

    @property
    def vehicles(self) -> tuple[int, ...]:
        """The UAVs known, in id order."""
        return tuple(sorted(self._hands))

    def holding(self, uav_id: int) -> bool:
        """Whether UAV ``uav_id`` carries a brick."""
        h = self._hands.get(uav_id)
        return h is not None and h.holding

    def gripper_closed(self, uav_id: int) -> bool | None:
        """The gripper state last :meth:`observe` d (None: never observed)."""
        h = self._hands.get(uav_id)
        return None if h is None else h.closed

    # -- zones ----------------------------------------------------------------------------------
    def in_stock_zone(self, north_m: float, east_m: float, down_m: float) -> bool:
        """True if a gripper at this point (local NED metres) reaches a brick of the stock (its
        point, or one of the site's pick pads)."""
        t = self.tol
        for sn, se, sd in (self.site.stock, *self.site.pads):
            if math.hypot(north_m - sn, east_m - se) > t.stock_radius_m:
                continue
            if -t.below_slack_m <= sd - down_m <= t.stock_max_height_m:
                return True
        return False

    # -- events ---------------------------------------------------------------------------------
    def grab(self, uav_id: int, north_m: float, east_m: float, down_m: float) -> GripperResult:
        """UAV ``uav_id``'s gripper closes at this point."""
        h = self._of(uav_id)
        if h.holding:
            return GripperResult(GripperOutcome.ALREADY_HOLDING)
        if not self.in_stock_zone(north_m, east_m, down_m):
            return GripperResult(GripperOutcome.NOTHING_TO_GRAB)
        if h.rng.random() >= h.fail_prob:
            h.holding = True
            return GripperResult(GripperOutcome.GRABBED)
        return GripperResult(GripperOutcome.GRAB_FAILED)

    def release(self, uav_id: int, north_m: float, east_m: float, down_m: float, time_s: float) -> GripperResult:
        """UAV ``uav_id``'s gripper opens at this point, at ``time_s`` (seconds, the caller's clock)."""
        h = self._of(uav_id)
        if not h.holding:
            return GripperResult(GripperOutcome.NOTHING_HELD)
        t = self.tol
        site = self.site
        idx = site.match_release(north_m, east_m, down_m, radius_m=t.slot_radius_m, max_height_m=t.slot_max_height_m,
                                 below_slack_m=t.below_slack_m)
        if idx is None:
            h.holding = False
            site.record_drop()
            return GripperResult(GripperOutcome.DROPPED)
        brick_id = site.slots[idx].brick_id
        if site.is_filled(idx):
            h.holding = False
            site.record_drop()
            return GripperResult(GripperOutcome.DROPPED_ON_FILLED, idx, brick_id)
        if h.rng.random() < h.fail_prob:
            return GripperResult(GripperOutcome.RELEASE_FAILED, idx, brick_id)
        h.holding = False
        site.fill(idx, uav_id=uav_id, time_s=time_s)
        return GripperResult(GripperOutcome.PLACED, idx, brick_id)

    def observe(self, uav_id: int, *, closed: bool, north_m: float, east_m: float, down_m: float,
                time_s: float) -> GripperResult | None:
        """UAV ``uav_id``'s gripper seen ``closed`` (or open) with its gripper point here, at
        ``time_s``: a change of state is a :meth:`grab` or a :meth:`release`, and its result is
        returned; no change (or the first sighting open) returns None. A gripper first seen
        closed grabs there (a vehicle switched on holding nothing at the stock grabs a brick)."""
        h = self._of(uav_id)
        was, h.closed = h.closed, bool(closed)
        if was is None and not closed or was == bool(closed):
            return None
        if closed:
            return self.grab(uav_id, north_m, east_m, down_m)
        return self.release(uav_id, north_m, east_m, down_m, time_s)

    def lose(self, uav_id: int) -> bool:
        """UAV ``uav_id`` crashed: a brick it held is lost (counted as dropped). Returns whether one was held."""
        h = self._hands.get(uav_id)
        if h is not None and h.holding:
            h.holding = False
            self.site.record_drop()
            return True
        return False

    def __repr__(self) -> str:
        held = [k for k, h in sorted(self._hands.items()) if h.holding]
        return f"WorkSite({self.site!r}, p={self.fail_prob:g}, holding={held})"


def _check_p(p: float) -> None:
    if not (isinstance(p, (int, float)) and 0.0 <= p <= 1.0):
        raise SiteError(f"gripper failure probability must be in [0, 1], got {p!r}")

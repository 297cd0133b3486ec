"""The brick gripper of a mock vehicle and its contract.

The gripper point is the vehicle's reported position (no offset): local NED metres. A vehicle
holds at most one brick. ``MAV_CMD_DO_GRIPPER`` param2 selects the action
(``GRIPPER_ACTION_RELEASE`` = 0, ``GRIPPER_ACTION_GRAB`` = 1); param1 (gripper instance) is ignored.
``p`` is the vehicle's gripper failure probability; every random draw comes from the vehicle's
own seeded :class:`random.Random`, so runs are reproducible.

The COMMAND_ACK result always tells the state *after* the command:

=========================================  ====================  ==================  =========
Situation                                  Outcome               MAV_RESULT          Holding
=========================================  ====================  ==================  =========
GRAB, in the stock zone, draw >= p         ``GRABBED``           ACCEPTED (0)        yes
GRAB, in the stock zone, draw < p          ``GRAB_FAILED``       FAILED (4)          no
GRAB, outside the stock zone               ``NOTHING_TO_GRAB``   DENIED (2)          no
GRAB while already holding                 ``ALREADY_HOLDING``   ACCEPTED (0)        yes
RELEASE over an empty slot, draw >= p      ``PLACED``            ACCEPTED (0)        no
RELEASE over an empty slot, draw < p       ``RELEASE_FAILED``    FAILED (4)          yes
RELEASE over a filled slot                 ``DROPPED_ON_FILLED`` DENIED (2)          no
RELEASE where no slot matches              ``DROPPED``           DENIED (2)          no
RELEASE while holding nothing              ``NOTHING_HELD``      DENIED (2)          no
param2 neither 0 nor 1                     ``INVALID_ACTION``    UNSUPPORTED (3)     unchanged
=========================================  ====================  ==================  =========

Zones (defaults of :class:`GripperTolerances`):

- *stock zone*: horizontal distance to the stock point, or to one of the site's pick pads,
  <= ``stock_radius_m`` (1.0 m) and the gripper between ``-below_slack_m`` (0.05 m) and
  ``stock_max_height_m`` (0.5 m) above that point (above the ground there, for a point on the
  ground).
- *slot match*: a slot matches when its brick centre is within ``slot_radius_m`` (0.3 m)
  horizontally and the gripper is between ``-below_slack_m`` and ``slot_max_height_m`` (0.6 m)
  above that centre; of several matches the nearest in 3-D wins. The mock does not check
  support or layer order.

Dropped bricks (``DROPPED*`` and bricks held by a crashing vehicle) are counted in
:attr:`skymason.mock_autopilot.site.Site.dropped_bricks`. ``ALREADY_HOLDING`` does not draw; a GRAB
resent as COMMAND_INT after a lost ACK is therefore harmless.
"""

from __future__ import annotations

import enum
import math
import random
from dataclasses import dataclass

from skymason.mock_autopilot.errors import ConfigError
from skymason.mock_autopilot.site import Site

__all__ = ["GripperTolerances", "GripperOutcome", "GripperResult", "Gripper", "GRIPPER_ACTION_RELEASE", "GRIPPER_ACTION_GRAB"]

GRIPPER_ACTION_RELEASE = 0
GRIPPER_ACTION_GRAB = 1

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
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"gripper tolerance {name} must be a finite number >= 0, got {v!r}")


class GripperOutcome(enum.Enum):
    """What a gripper command did; ``mav_result`` is the COMMAND_ACK result, ``holding`` the state after."""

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
    """Outcome of one gripper command; ``slot_index``/``brick_id`` name the slot a release matched."""

    outcome: GripperOutcome
    slot_index: int | None = None
    brick_id: int | None = None

    @property
    def mav_result(self) -> int:
        return self.outcome.mav_result


class Gripper:
    """The gripper of UAV ``uav_id`` on ``site``; ``fail_prob`` in [0, 1], ``rng`` seeded by the caller."""

    def __init__(self, site: Site, uav_id: int, *, fail_prob: float, rng: random.Random, tolerances: GripperTolerances | None = None):
        if not (0.0 <= fail_prob <= 1.0):
            raise ConfigError(f"gripper failure probability must be in [0, 1], got {fail_prob!r}")
        self.site = site
        self.uav_id = uav_id
        self.fail_prob = fail_prob
        self.rng = rng
        self.tol = tolerances or GripperTolerances()
        self.holding = False

    def in_stock_zone(self, north_m: float, east_m: float, down_m: float) -> bool:
        """True if the gripper point (local NED metres) can reach a brick at the stock (its
        point, or one of the site's pick pads)."""
        for sn, se, sd in (self.site.stock, *self.site.pads):
            if math.hypot(north_m - sn, east_m - se) > self.tol.stock_radius_m:
                continue
            height = sd - down_m
            if -self.tol.below_slack_m <= height <= self.tol.stock_max_height_m:
                return True
        return False

    def _succeeds(self) -> bool:
        return self.rng.random() >= self.fail_prob

    def command(self, action: float, north_m: float, east_m: float, down_m: float, time_s: float) -> GripperResult:
        """Run ``DO_GRIPPER`` with param2 = ``action`` at the gripper point; sim time ``time_s``."""
        if action == GRIPPER_ACTION_GRAB:
            return self.grab(north_m, east_m, down_m)
        if action == GRIPPER_ACTION_RELEASE:
            return self.release(north_m, east_m, down_m, time_s)
        return GripperResult(GripperOutcome.INVALID_ACTION)

    def grab(self, north_m: float, east_m: float, down_m: float) -> GripperResult:
        if self.holding:
            return GripperResult(GripperOutcome.ALREADY_HOLDING)
        if not self.in_stock_zone(north_m, east_m, down_m):
            return GripperResult(GripperOutcome.NOTHING_TO_GRAB)
        if self._succeeds():
            self.holding = True
            return GripperResult(GripperOutcome.GRABBED)
        return GripperResult(GripperOutcome.GRAB_FAILED)

    def release(self, north_m: float, east_m: float, down_m: float, time_s: float) -> GripperResult:
        if not self.holding:
            return GripperResult(GripperOutcome.NOTHING_HELD)
        t = self.tol
        idx = self.site.match_release(
            north_m, east_m, down_m, radius_m=t.slot_radius_m, max_height_m=t.slot_max_height_m, below_slack_m=t.below_slack_m
        )
        if idx is None:
            self.holding = False
            self.site.record_drop()
            return GripperResult(GripperOutcome.DROPPED)
        brick_id = self.site.slots[idx].brick_id
        if self.site.is_filled(idx):
            self.holding = False
            self.site.record_drop()
            return GripperResult(GripperOutcome.DROPPED_ON_FILLED, idx, brick_id)
        if not self._succeeds():
            return GripperResult(GripperOutcome.RELEASE_FAILED, idx, brick_id)
        self.holding = False
        self.site.fill(idx, uav_id=self.uav_id, time_s=time_s)
        return GripperResult(GripperOutcome.PLACED, idx, brick_id)

    def lose_brick(self) -> bool:
        """The vehicle crashed: a held brick is lost (counted as dropped). Returns whether one was held."""
        if self.holding:
            self.holding = False
            self.site.record_drop()
            return True
        return False

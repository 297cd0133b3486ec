"""The brick gripper of a mock vehicle: the work site's model behind DO_GRIPPER.

The gripper point is the vehicle's reported position (less ``gripper_offset_m``): local NED
metres. ``MAV_CMD_DO_GRIPPER`` param2 selects the action (``GRIPPER_ACTION_RELEASE`` = 0,
``GRIPPER_ACTION_GRAB`` = 1; anything else is ``INVALID_ACTION``, UNSUPPORTED (3), the state
unchanged); param1 (gripper instance) is ignored. Each command is one event of the work site's
model, :class:`skymason.worksite.model.WorkSite`, whose module docstring is the contract (the
outcome table, the zones, the draws): the mock's built-in site and the site process
(``skymason site``, watching any autopilot's gripper servo) decide with the same code. ``p`` is
the vehicle's gripper failure probability; its draws come from the vehicle's own seeded
:class:`random.Random`. The COMMAND_ACK result tells the state *after* the command (an
autopilot whose ACK reports the grasp, ``SKM_GRASP_ACK`` = 1); ``ALREADY_HOLDING`` does not
draw, so a GRAB resent as COMMAND_INT after a lost ACK is harmless.

Dropped bricks (``DROPPED*`` and bricks held by a crashing vehicle) are counted in
:attr:`skymason.worksite.site.Site.dropped_bricks`.
"""

from __future__ import annotations

import random

from skymason.mock_autopilot.errors import ConfigError
from skymason.worksite.model import GripperOutcome, GripperResult, GripperTolerances, WorkSite
from skymason.worksite.site import Site

__all__ = ["GripperTolerances", "GripperOutcome", "GripperResult", "Gripper", "GRIPPER_ACTION_RELEASE", "GRIPPER_ACTION_GRAB"]

GRIPPER_ACTION_RELEASE = 0
GRIPPER_ACTION_GRAB = 1


class Gripper:
    """The gripper of UAV ``uav_id`` on ``site``; ``fail_prob`` in [0, 1], ``rng`` seeded by the
    caller. Its outcomes are a :class:`~skymason.worksite.model.WorkSite` of its own over the
    fleet's shared ``site`` (the bricks are shared; what this vehicle carries is its own)."""

    def __init__(self, site: Site, uav_id: int, *, fail_prob: float, rng: random.Random, tolerances: GripperTolerances | None = None):
        if not (0.0 <= fail_prob <= 1.0):
            raise ConfigError(f"gripper failure probability must be in [0, 1], got {fail_prob!r}")
        self.site = site
        self.uav_id = uav_id
        self.fail_prob = fail_prob
        self.rng = rng
        self.tol = tolerances or GripperTolerances()
        self.model = WorkSite(site, fail_prob=fail_prob, tolerances=self.tol)
        self.model.join(uav_id, fail_prob=fail_prob, rng=rng)

    @property
    def holding(self) -> bool:
        return self.model.holding(self.uav_id)

    @holding.setter
    def holding(self, value: bool) -> None:  # (tests and fault set-ups put a brick in the gripper)
        self.model._of(self.uav_id).holding = bool(value)

    def in_stock_zone(self, north_m: float, east_m: float, down_m: float) -> bool:
        """True if the gripper point (local NED metres) can reach a brick at the stock (its
        point, or one of the site's pick pads)."""
        return self.model.in_stock_zone(north_m, east_m, down_m)

    def command(self, action: float, north_m: float, east_m: float, down_m: float, time_s: float) -> GripperResult:
        """Run ``DO_GRIPPER`` with param2 = ``action`` at the gripper point; sim time ``time_s``."""
        if action == GRIPPER_ACTION_GRAB:
            return self.grab(north_m, east_m, down_m)
        if action == GRIPPER_ACTION_RELEASE:
            return self.release(north_m, east_m, down_m, time_s)
        return GripperResult(GripperOutcome.INVALID_ACTION)

    def grab(self, north_m: float, east_m: float, down_m: float) -> GripperResult:
        return self.model.grab(self.uav_id, north_m, east_m, down_m)

    def release(self, north_m: float, east_m: float, down_m: float, time_s: float) -> GripperResult:
        return self.model.release(self.uav_id, north_m, east_m, down_m, time_s)

    def lose_brick(self) -> bool:
        """The vehicle crashed: a held brick is lost (counted as dropped). Returns whether one was held."""
        return self.model.lose(self.uav_id)

"""Messages between robots and the centralized planner (paper section IV).

Robots send the ``*Request``/notification messages; the planner answers each with exactly
one reply. They are plain frozen, keyword-only dataclasses, so they can be queued, logged
or sent over any link.
"""

from __future__ import annotations

from dataclasses import dataclass

from skymason.planner.geometry import Ned

__all__ = [
    "TaskRequest", "PlaceCheck", "Placed", "Dropped", "Lost", "Progress",
    "Task", "Wait", "GoHome", "Go", "Hold", "Closed", "Abandon", "Ack",
    "RobotMessage", "Reply",
]


# -- robot -> planner -------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True, slots=True)
class TaskRequest:
    """Robot ``uav`` at ``position`` (local NED metres) asks for its next task."""

    uav: int
    position: Ned


@dataclass(frozen=True, kw_only=True, slots=True)
class PlaceCheck:
    """Robot ``uav`` is at the wall holding ``brick``: may it place it now?"""

    uav: int
    brick: int


@dataclass(frozen=True, kw_only=True, slots=True)
class Placed:
    """Robot ``uav`` placed ``brick`` on the wall."""

    uav: int
    brick: int


@dataclass(frozen=True, kw_only=True, slots=True)
class Dropped:
    """Robot ``uav`` dropped ``brick`` (its slot was filled by another UAV)."""

    uav: int
    brick: int


@dataclass(frozen=True, kw_only=True, slots=True)
class Lost:
    """The ground link reports robot ``uav`` lost (``reason`` ``lost``: e.g. heartbeat
    timeout), or the robot retires itself (``gave_up``: its gripper failed every attempt)."""

    uav: int
    reason: str = "lost"


@dataclass(frozen=True, kw_only=True, slots=True)
class Progress:
    """Robot ``uav`` is still at work on ``brick``: it finished one step (a grasp attempt, a
    release attempt, the flight to the wall). A robot that reports progress is alive, even
    when its task overran the planner's belief (a lossy link doubles every action's time)."""

    uav: int
    brick: int


RobotMessage = TaskRequest | PlaceCheck | Placed | Dropped | Lost | Progress


# -- planner -> robot -------------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True, slots=True)
class Task:
    """Execute the pick-and-place of ``brick``. ``risky`` tasks may not be feasible yet;
    ``expected_done_s`` is the planner's belief ct(r, b) of the completion time (mission s)."""

    brick: int
    risky: bool
    expected_done_s: float


@dataclass(frozen=True, kw_only=True, slots=True)
class Wait:
    """No candidate now: wait ``retry_after_s`` seconds and ask again."""

    retry_after_s: float


@dataclass(frozen=True, kw_only=True, slots=True)
class GoHome:
    """The structure is complete: go home."""


@dataclass(frozen=True, kw_only=True, slots=True)
class Go:
    """Place the brick now."""


@dataclass(frozen=True, kw_only=True, slots=True)
class Hold:
    """Dependencies are not all placed yet: hold ``retry_after_s`` seconds and check again."""

    retry_after_s: float


@dataclass(frozen=True, kw_only=True, slots=True)
class Closed:
    """The brick is already on the wall: drop the one you hold."""


@dataclass(frozen=True, kw_only=True, slots=True)
class Abandon:
    """A dependency of the brick you hold has nobody bringing it (its UAV was lost) and no
    free UAV took it: drop your brick and ask for a task again."""


@dataclass(frozen=True, kw_only=True, slots=True)
class Ack:
    """Notification received."""


Reply = Task | Wait | GoHome | Go | Hold | Closed | Abandon | Ack

"""What a grasp or a release did: the outcome of a DO_GRIPPER, by grasp source.

Both MAVLink adapters decide with :func:`grasp_outcome`, so they agree on every case.

How a MAVLink adapter knows the outcome of a grasp or a release:

``ack``
    the DO_GRIPPER COMMAND_ACK tells it (skymason's mock autopilot: ACCEPTED = held / placed,
    FAILED = not held / still held, DENIED on a release = the brick fell). A real PX4 or
    ArduPilot ACK means only "actuator commanded" (ArduPilot answers FAILED only when the
    gripper is disabled; PX4 ACCEPTED once the actuator moved): neither senses the brick.
``sensor``
    a grasp sensor reports it, e.g. a companion computer with a switch or load cell in the
    gripper: NAMED_VALUE_INT named ``GRASP`` from the vehicle's system id, 1 = a brick is
    held, 0 = none, sent after every gripper action (the mock emulates it). A release that
    empties the gripper counts as placed; the site observation confirms it where there is one.
``unconfirmed``
    trust the actuator: an ACCEPTED grab is taken as held and an ACCEPTED release as placed.
    Nothing confirms either; use it only where the placement is checked otherwise.

Whose ACK reports a grasp: an adapter asks the autopilot for the parameter
:data:`GRASP_ACK_PARAM` (``SKM_GRASP_ACK``, a float, 1 = "my DO_GRIPPER ACK tells what happened
to the brick"); skymason's mock answers 1 (0 in its ``strict`` profile, whose ACK says only that
the actuator moved); PX4, ArduPilot and any other autopilot do not know it and are taken not
to. ``ack`` on such an autopilot is warned about (:func:`ack_blind_warning`) and its placements
count as unconfirmed.

How a placement was confirmed (:func:`confirmation_of`, the ``confirmed_by`` of a ``place_ok``
event, counted in the mission summary), one of :data:`CONFIRMATIONS`: ``sensor`` (the grasp
sensor), ``site`` (the site observation showed the brick on the wall, ``--confirm-place``),
``grasp_ack`` (the ACK of an autopilot that reports grasps), ``simulated`` (the in-process
simulation, which knows) and ``ack_only`` (an ACK that says only that the actuator moved, or
``--grasp unconfirmed``: nothing confirmed it).
"""

from __future__ import annotations

from skymason.vehicles.base import VehicleError

__all__ = ["GRASP_SOURCES", "GRASP_SENSOR_NAME", "GRASP_ACK_PARAM", "CONFIRMATIONS", "CONFIRMED", "grasp_outcome",
           "gripper_outcome", "no_sensor_report", "confirmation_of", "ack_blind_warning"]

GRASP_SOURCES = ("ack", "sensor", "unconfirmed")
GRASP_SENSOR_NAME = "GRASP"
"""NAMED_VALUE_INT name of the grasp sensor (1 = a brick is held, 0 = none)."""

GRASP_ACK_PARAM = "SKM_GRASP_ACK"
"""The parameter by which an autopilot says its DO_GRIPPER ACK reports the grasp (1) or not (0)."""

CONFIRMATIONS = ("sensor", "site", "grasp_ack", "simulated", "ack_only")
"""How a placement can be confirmed (module docstring); all but ``ack_only`` confirm it."""
CONFIRMED = frozenset(CONFIRMATIONS[:-1])

GRIPPER_ACTION_RELEASE = 0
GRIPPER_ACTION_GRAB = 1
_ACCEPTED, _FAILED = 0, 4  # MAV_RESULT


def gripper_outcome(action: int, mav_result: int, holding_before: bool) -> tuple[bool, bool]:
    """``(ok, holding_after)`` of a DO_GRIPPER ``action`` (0 release, 1 grab) answered
    ``mav_result``, by the ACK contract of skymason's mock (grasp source ``ack``): a grab is
    ``ok`` (and the brick held) only if ACCEPTED; a release is ``ok`` (brick placed, nothing
    held) only if ACCEPTED, FAILED leaves the brick in the gripper, anything else (DENIED: the
    slot was filled or there is none) means the brick fell.

    >>> gripper_outcome(GRIPPER_ACTION_GRAB, 0, False)
    (True, True)
    >>> gripper_outcome(GRIPPER_ACTION_RELEASE, 4, True)
    (False, True)
    >>> gripper_outcome(GRIPPER_ACTION_RELEASE, 2, True)
    (False, False)
    """
    ok = mav_result == _ACCEPTED
    if action == GRIPPER_ACTION_GRAB:
        return ok, ok
    if action == GRIPPER_ACTION_RELEASE:
        return ok, holding_before and mav_result == _FAILED
    raise ValueError(f"unknown gripper action {action}")


def grasp_outcome(source: str, action: int, mav_result: int, holding_before: bool,
                  sensor_held: bool | None = None) -> tuple[bool, bool]:
    """``(ok, holding_after)`` of a gripper ``action`` by grasp ``source``; ``sensor_held``
    is the grasp sensor's first report after the command (needed for ``sensor``).

    >>> grasp_outcome("sensor", GRIPPER_ACTION_GRAB, 0, False, sensor_held=False)  # ACK says moved; no brick
    (False, False)
    >>> grasp_outcome("sensor", GRIPPER_ACTION_RELEASE, 0, True, sensor_held=False)
    (True, False)
    >>> grasp_outcome("unconfirmed", GRIPPER_ACTION_GRAB, 0, False)
    (True, True)
    >>> grasp_outcome("unconfirmed", GRIPPER_ACTION_GRAB, 4, False)  # ArduPilot, gripper disabled
    (False, False)
    """
    if source == "ack":
        return gripper_outcome(action, mav_result, holding_before)
    if action not in (GRIPPER_ACTION_GRAB, GRIPPER_ACTION_RELEASE):
        raise ValueError(f"unknown gripper action {action}")
    grab = action == GRIPPER_ACTION_GRAB
    if source == "sensor":
        if sensor_held is None:
            raise ValueError("the sensor grasp source needs the sensor's report")
        return (sensor_held, sensor_held) if grab else (not sensor_held, sensor_held)
    if source == "unconfirmed":
        ok = mav_result == _ACCEPTED
        return (ok, ok) if grab else (ok, holding_before and not ok)
    raise ValueError(f"grasp source must be one of {', '.join(GRASP_SOURCES)}, got {source!r}")


def no_sensor_report(uav_id: int, timeout_s: float) -> VehicleError:
    """The error of a grasp sensor that did not report after a gripper command."""
    return VehicleError(uav_id, f"no {GRASP_SENSOR_NAME} grasp sensor report (NAMED_VALUE_INT) within {timeout_s:g} s "
                                "of the gripper command: is the sensor running? (else choose --grasp ack or unconfirmed)")


def confirmation_of(source: str, ack_reports_grasp: bool | None) -> str:
    """What confirms a release reported placed with grasp ``source`` on an autopilot whose ACK
    does (``True``) or does not (``False``, ``None``: not known) report grasps.

    >>> confirmation_of("ack", True), confirmation_of("ack", None), confirmation_of("sensor", False)
    ('grasp_ack', 'ack_only', 'sensor')
    >>> confirmation_of("unconfirmed", True)
    'ack_only'
    """
    if source == "sensor":
        return "sensor"
    if source == "ack" and ack_reports_grasp:
        return "grasp_ack"
    return "ack_only"


def ack_blind_warning(uav_id: int) -> str:
    """The start-up warning for ``--grasp ack`` on an autopilot whose ACK does not report grasps."""
    return (f"UAV {uav_id}: --grasp ack, but this autopilot's DO_GRIPPER ACK does not report a grasp (it does not "
            f"answer {GRASP_ACK_PARAM} = 1; PX4's and ArduPilot's ACK says only that the actuator moved): every "
            "placement will be UNCONFIRMED; use --grasp sensor (a grasp sensor) or --confirm-place (the site observation)")

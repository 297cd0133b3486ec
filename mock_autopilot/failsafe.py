"""What each autopilot does when a failsafe triggers: the parameter values of PX4 and
ArduCopter turned into actions, pure and sans-IO.

An action is a tuple of :class:`Action`, tried in order until one can run (the autopilots'
own fallbacks: PX4 escalates Hold -> Return -> Land -> Descend when a mode cannot run, e.g.
without a position estimate; ArduCopter's "SmartRTL or RTL or Land"). The mock has no
SmartRTL, so that step always falls through, as ArduCopter's does when SmartRTL has no path.
``LAND`` is PX4's Land or Descend (both report AUTO.LAND) and ArduCopter's LAND; it can always run.

Sources (read in the autopilots' code): PX4 ``src/modules/commander/failsafe/failsafe.cpp``
(``fromNavDllOrRclActParam``, ``fromGfActParam``, ``fromBatteryWarningActParam``,
``checkModeFallback``), ``commander_params.yaml``, ``geofence_params.yaml``; ArduCopter
``fence.cpp``/``AC_Fence.cpp`` (FENCE_ACTION), ``events.cpp`` (FS_THR_ENABLE, FS_GCS_ENABLE,
BATT_FS_*_ACT), ``ekf_check.cpp`` (FS_EKF_ACTION).

>>> def names(chain): return [a.name for a in chain]
>>> names(px4_link_loss_action(2)), names(ardupilot_fence_action(3))
(['RTL', 'LAND'], ['SMART_RTL', 'RTL', 'LAND'])
>>> [names(px4_battery_action(3, level)) for level in (BATTERY_LOW, BATTERY_CRITICAL, BATTERY_EMERGENCY)]
[['WARN'], ['RTL', 'LAND'], ['LAND']]
"""

from __future__ import annotations

import enum

__all__ = [
    "Action", "BATTERY_OK", "BATTERY_LOW", "BATTERY_CRITICAL", "BATTERY_EMERGENCY",
    "px4_link_loss_action", "px4_geofence_action", "px4_battery_action", "px4_battery_level",
    "ardupilot_fence_action", "ardupilot_gcs_action", "ardupilot_throttle_action", "ardupilot_battery_action",
    "ardupilot_ekf_action", "FALLBACK",
]


class Action(enum.Enum):
    NONE = "none"            # nothing, not even a message
    WARN = "warn"            # a STATUSTEXT only
    HOLD = "hold"            # PX4 Hold (AUTO.LOITER)
    BRAKE = "brake"          # ArduCopter BRAKE
    ALT_HOLD = "alt_hold"    # ArduCopter ALT_HOLD (no position needed)
    SMART_RTL = "smart_rtl"  # ArduCopter SMART_RTL: not in the mock, falls through
    RTL = "rtl"
    LAND = "land"
    TERMINATE = "terminate"  # motors off: the vehicle falls
    DISARM = "disarm"        # PX4 "Disarm" (lockdown): motors off


FALLBACK: dict[Action, tuple[Action, ...]] = {
    Action.HOLD: (Action.HOLD, Action.RTL, Action.LAND),
    Action.RTL: (Action.RTL, Action.LAND),
}
"""PX4's escalation when the selected action's mode cannot run (``FailsafeBase``): Hold ->
Return -> Land/Descend."""

BATTERY_OK, BATTERY_LOW, BATTERY_CRITICAL, BATTERY_EMERGENCY = 0, 1, 2, 3
"""Battery warning levels (PX4's ``battery_status_s::WARNING_*``)."""


# ---------------------------------------------------------------------------- PX4 ---
def _px4(action: Action) -> tuple[Action, ...]:
    return FALLBACK.get(action, (action,))


def px4_link_loss_action(value: int) -> tuple[Action, ...]:
    """``NAV_DLL_ACT`` / ``NAV_RCL_ACT``: 0 disabled, 1 Hold, 2 Return, 3 Land, 5 Terminate,
    6 Disarm, 7 Hold without failsafe (a mode change to Hold)."""
    table = {1: Action.HOLD, 2: Action.RTL, 3: Action.LAND, 5: Action.TERMINATE, 6: Action.DISARM, 7: Action.HOLD}
    return _px4(table.get(int(value), Action.NONE))


def px4_geofence_action(value: int) -> tuple[Action, ...]:
    """``GF_ACTION``: 0 none, 1 warning, 2 Hold, 3 Return, 4 Terminate, 5 Land (other values: warning)."""
    table = {0: Action.NONE, 2: Action.HOLD, 3: Action.RTL, 4: Action.TERMINATE, 5: Action.LAND}
    return _px4(table.get(int(value), Action.WARN))


def px4_battery_level(remaining: float, low: float, critical: float, emergency: float) -> int:
    """The warning level of ``remaining`` (0..1) against ``BAT_LOW_THR``, ``BAT_CRIT_THR``,
    ``BAT_EMERGEN_THR``.

    >>> [px4_battery_level(r, 0.15, 0.07, 0.05) for r in (0.5, 0.12, 0.06, 0.04)]
    [0, 1, 2, 3]
    """
    if remaining < emergency:
        return BATTERY_EMERGENCY
    if remaining < critical:
        return BATTERY_CRITICAL
    if remaining < low:
        return BATTERY_LOW
    return BATTERY_OK


def px4_battery_action(value: int, level: int) -> tuple[Action, ...]:
    """``COM_LOW_BAT_ACT`` at a warning ``level``: 0 warning; 2 Land (critical and
    emergency); 3 Return at critical, Land at emergency. Low is always a warning."""
    if level <= BATTERY_OK:
        return (Action.NONE,)
    if level == BATTERY_LOW or int(value) not in (2, 3):
        return (Action.WARN,)
    if int(value) == 2:
        return (Action.LAND,)
    return _px4(Action.RTL) if level == BATTERY_CRITICAL else (Action.LAND,)


# ---------------------------------------------------------------------- ArduPilot ---
def ardupilot_fence_action(value: int) -> tuple[Action, ...]:
    """``FENCE_ACTION`` (Copter): 0 report only, 1 RTL or Land, 2 always Land, 3 SmartRTL or
    RTL or Land, 4 Brake or Land, 5 SmartRTL or Land (other values: as 1)."""
    table = {
        0: (Action.WARN,), 1: (Action.RTL, Action.LAND), 2: (Action.LAND,),
        3: (Action.SMART_RTL, Action.RTL, Action.LAND), 4: (Action.BRAKE, Action.LAND), 5: (Action.SMART_RTL, Action.LAND),
    }
    return table.get(int(value), table[1])


def ardupilot_gcs_action(value: int) -> tuple[Action, ...]:
    """``FS_GCS_ENABLE`` (Copter, the ground-station failsafe): 0 disabled, 1 RTL, 2 (removed
    in 4.0: RTL), 3 SmartRTL or RTL, 4 SmartRTL or Land, 5 Land, 6 DO_LAND_START or RTL (no
    landing sequence in the mock: RTL), 7 Brake or Land."""
    table = {
        0: (Action.NONE,), 1: (Action.RTL, Action.LAND), 2: (Action.RTL, Action.LAND),
        3: (Action.SMART_RTL, Action.RTL, Action.LAND), 4: (Action.SMART_RTL, Action.LAND), 5: (Action.LAND,),
        6: (Action.RTL, Action.LAND), 7: (Action.BRAKE, Action.LAND),
    }
    return table.get(int(value), (Action.NONE,))


def ardupilot_throttle_action(value: int) -> tuple[Action, ...]:
    """``FS_THR_ENABLE`` (Copter, the RC failsafe): 0 disabled, 1 RTL, 2 (removed: RTL),
    3 Land, 4 SmartRTL or RTL, 5 SmartRTL or Land, 6 DO_LAND_START or RTL, 7 Brake or Land."""
    table = {
        0: (Action.NONE,), 1: (Action.RTL, Action.LAND), 2: (Action.RTL, Action.LAND), 3: (Action.LAND,),
        4: (Action.SMART_RTL, Action.RTL, Action.LAND), 5: (Action.SMART_RTL, Action.LAND),
        6: (Action.RTL, Action.LAND), 7: (Action.BRAKE, Action.LAND),
    }
    return table.get(int(value), (Action.NONE,))


def ardupilot_battery_action(value: int) -> tuple[Action, ...]:
    """``BATT_FS_LOW_ACT`` / ``BATT_FS_CRT_ACT``: 0 none (a warning), 1 Land, 2 RTL,
    3 SmartRTL or RTL, 4 SmartRTL or Land, 5 Terminate, 6 DO_LAND_START or RTL, 7 Brake or Land."""
    table = {
        1: (Action.LAND,), 2: (Action.RTL, Action.LAND), 3: (Action.SMART_RTL, Action.RTL, Action.LAND),
        4: (Action.SMART_RTL, Action.LAND), 5: (Action.TERMINATE,), 6: (Action.RTL, Action.LAND),
        7: (Action.BRAKE, Action.LAND),
    }
    return table.get(int(value), (Action.WARN,))


def ardupilot_ekf_action(value: int) -> tuple[Action, ...]:
    """``FS_EKF_ACTION``: 1 Land, 2 AltHold, 3 Land even in STABILIZE (other values: Land)."""
    return (Action.ALT_HOLD,) if int(value) == 2 else (Action.LAND,)

"""What a mock vehicle is configured with (:class:`VehicleConfig`), its named profiles, and the
constants of its MAVLink face (telemetry streams and their rates, sensor flags)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink2

from skymason.mock_autopilot.errors import ConfigError
from skymason.vehicles.geo import DEFAULT_HOME, GeoOrigin
from skymason.mock_autopilot.gripper import GripperTolerances
from skymason.vehicles.signing import SigningKeyError, parse_signing_key

__all__ = ['VehicleConfig', 'AUTOPILOTS', 'DEFAULT_STREAMS', 'FORCE_DISARM_MAGIC', 'PROFILES', 'GRASP_SENSOR_NAME',
           'GRIP_GRAB_PWM', 'GRIP_RELEASE_PWM', 'GRIP_NEUTRAL_PWM']


M = mavlink2
AUTOPILOTS = ("px4", "ardupilot")
PROFILES: dict[str, dict[str, object]] = {
    "default": {},
    "strict": {"armable_after_s": 3.0, "modes_need_arming": True, "takeoff_to_param": True,
               "gripper_ack": "actuator", "gripper_offset_m": 0.3},
}
"""Named sets of :class:`VehicleConfig` fields. ``strict``: not armable for 3 s after boot,
mode switches denied while disarmed, take-off to the take-off parameter's height, and a
gripper whose ACK only says the actuator moved (the grasp is told by the GRASP sensor) 0.3 m
below the vehicle's position. (Every profile has each vehicle's home where it booted.)"""
FORCE_DISARM_MAGIC = 21196
"""ARM_DISARM param2 value that forces a disarm in the air (PX4/ArduPilot convention)."""
_INT32_MAX = 2**31 - 1

# message id -> (sim-time rate in Hz, cap on the wall-clock rate in Hz)
DEFAULT_STREAMS: dict[int, tuple[float, float]] = {
    M.MAVLINK_MSG_ID_HEARTBEAT: (1.0, 10.0),
    M.MAVLINK_MSG_ID_SYS_STATUS: (1.0, 5.0),
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: (1.0, 10.0),
    M.MAVLINK_MSG_ID_GPS_RAW_INT: (1.0, 5.0),
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: (10.0, 50.0),
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: (10.0, 50.0),
    M.MAVLINK_MSG_ID_ATTITUDE: (10.0, 20.0),
    M.MAVLINK_MSG_ID_VFR_HUD: (2.0, 5.0),
    M.MAVLINK_MSG_ID_HOME_POSITION: (0.5, 2.0),
    M.MAVLINK_MSG_ID_BATTERY_STATUS: (0.5, 2.0),
    M.MAVLINK_MSG_ID_MISSION_CURRENT: (1.0, 5.0),
    M.MAVLINK_MSG_ID_TUNNEL: (2.0, 10.0),
    M.MAVLINK_MSG_ID_NAMED_VALUE_INT: (2.0, 10.0),
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: (0.0, 50.0),
}
"""Telemetry streams: ``{msg_id: (rate_hz in sim time, max_wall_hz)}``. TUNNEL is the site state;
NAMED_VALUE_INT "GRASP" the grasp sensor (1: a brick is in the gripper, 0: none), as a
companion computer with a gripper sensor would report it; it is also sent right after every
gripper command's ACK. SERVO_OUTPUT_RAW (off unless asked for, MAV_CMD_SET_MESSAGE_INTERVAL
or REQUEST_MESSAGE) carries the gripper servo's PWM on output ``gripper_servo_output``, as
ArduPilot's SERVOn_FUNCTION 28 output does: what a site process watches
(:mod:`skymason.worksite.process`)."""

GRASP_SENSOR_NAME = "GRASP"

GRIP_GRAB_PWM, GRIP_RELEASE_PWM, GRIP_NEUTRAL_PWM = 1900, 1100, 1500
"""ArduPilot's gripper servo PWM defaults (GRIP_GRAB, GRIP_RELEASE, GRIP_NEUTRAL; AP_Gripper.cpp):
neutral at boot, the grab or release PWM after each command, held there."""

_SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_PREARM_CHECK
)


@dataclass(frozen=True)
class VehicleConfig:
    """Settings of one mock vehicle (metres, m/s, seconds; sim seconds unless said otherwise).

    ``spawn`` is the local NED point it boots on (``down`` clamped to the ground), ``home`` the
    geodetic site origin, ``fail_prob`` the gripper failure probability, ``packet_loss_pct``
    the chance (percent) of dropping each inbound and each outbound datagram, ``seed`` seeds
    the vehicle's random streams (mixed with the system id), ``speedup`` the sim/wall ratio of
    the driver (only used to convert the wall-clock caps ``max_wall_rate_hz`` and
    ``protocol_timeout_wall_s``), ``crash_at_s`` / ``outages`` (``(start_s, duration_s)``)
    scheduled faults in sim seconds since the fleet started, ``battery_endurance_s`` the sim
    flight time of a full battery, ``stream_rates_hz`` overrides of :data:`DEFAULT_STREAMS` rates.

    What a stricter autopilot does (the ``strict`` profile of :data:`PROFILES`):
    ``armable_after_s`` sim seconds after boot before the pre-arm checks pass (SYS_STATUS shows
    the PREARM_CHECK sensor unhealthy, arming answers TEMPORARILY_REJECTED with a
    "Preflight Fail" STATUSTEXT, like PX4 while its estimator settles); ``modes_need_arming``:
    DO_SET_MODE is DENIED while disarmed; ``takeoff_to_param``: NAV_TAKEOFF climbs to
    MIS_TAKEOFF_ALT (PILOT_TKOFF_ALT) whatever altitude it asks for; ``gripper_ack``
    ``"outcome"`` (the mock's contract: the ACK tells what happened to the brick) or
    ``"actuator"`` (as real PX4 and ArduPilot: ACCEPTED once the gripper moved; what happened
    is told only by the GRASP sensor); ``home_at_spawn``: HOME_POSITION is where the vehicle
    booted (its spawn point), as on a real vehicle, instead of the site origin, so vehicles'
    homes are metres apart and only a common site origin puts them in one frame;
    ``gripper_offset_m``: the gripper point is that far below the vehicle's position (a real
    vehicle's body stays above the brick it holds); ``grasp_sensor_lies_at``: the GRASP
    report after the n-th gripper command says the opposite of the truth, once (0: never).

    The site: ``builtin_site`` (default True) is the mock's own site deciding every grasp
    (:mod:`skymason.mock_autopilot.gripper`), answering the TUNNEL site protocol and sending the
    GRASP sensor. ``builtin_site=False`` makes the vehicle a plain autopilot as real firmware
    is: DO_GRIPPER moves the servo and is ACCEPTED (``gripper_ack`` becomes ``"actuator"``,
    SKM_GRASP_ACK 0), no TUNNEL site state, no GRASP report; the bricks are then a site
    process's business (``skymason site``), which watches the servo on
    ``gripper_servo_output`` (1-based, SERVO_OUTPUT_RAW; 8 as in ArduPilot's gripper.parm).

    Limits (commanded values are clamped to them, :mod:`skymason.mock_autopilot.physics`):
    ``max_speed_m_s`` horizontal (PX4 ``MPC_XY_VEL_MAX``), ``max_vertical_speed_m_s``,
    ``max_range_m`` from the site origin and ``max_altitude_m`` above the ground (a geofence).
    The effective speed limits are never below the configured cruise and climb speeds.

    Who may do what. ``signing_key`` (32 bytes, or 64 hex digits or a passphrase, see
    :func:`skymason.vehicles.signing.parse_signing_key`; never shown in a ``repr``) turns MAVLink 2
    signing on: every packet sent is signed (link id ``signing_link_id``), and unsigned,
    badly signed, replayed and stale packets are dropped and counted
    (:attr:`MockVehicle.signing_stats`). INJECT_FAILURE is then accepted from signed packets;
    without signing, only with ``allow_fault_injection`` and only from a configured link
    address (else DENIED). PARAM_SET is accepted from signed packets, or without signing from
    a configured link address (see :meth:`MockVehicle.receive_bytes`).
    """

    system_id: int
    autopilot: str = "px4"
    spawn: tuple[float, float, float] = (0.0, 0.0, 0.0)
    home: GeoOrigin = DEFAULT_HOME
    horizontal_speed_m_s: float = 2.0
    climb_rate_m_s: float = 1.0
    descent_rate_m_s: float = 1.0
    takeoff_alt_m: float = 2.5
    fail_prob: float = 0.0
    packet_loss_pct: float = 0.0
    seed: int = 0
    speedup: float = 1.0
    max_wall_rate_hz: float = 50.0
    gripper: GripperTolerances = field(default_factory=GripperTolerances)
    crash_at_s: float | None = None
    outages: tuple[tuple[float, float], ...] = ()
    battery_endurance_s: float = 1800.0
    protocol_timeout_wall_s: float = 1.0
    stream_rates_hz: Mapping[int, float] | None = None
    armable_after_s: float = 0.0
    modes_need_arming: bool = False
    takeoff_to_param: bool = False
    gripper_ack: str = "outcome"
    home_at_spawn: bool = True
    gripper_offset_m: float = 0.0
    grasp_sensor_lies_at: int = 0
    max_speed_m_s: float = 12.0
    max_vertical_speed_m_s: float = 5.0
    max_range_m: float = 5000.0
    max_altitude_m: float = 500.0
    signing_key: bytes | str | None = field(default=None, repr=False, compare=False)
    signing_link_id: int = 0
    allow_fault_injection: bool = False
    builtin_site: bool = True
    gripper_servo_output: int = 8

    def __post_init__(self) -> None:
        if not self.builtin_site:  # a plain autopilot: its ACK says only that the servo moved
            object.__setattr__(self, "gripper_ack", "actuator")
        if not (isinstance(self.gripper_servo_output, int) and 1 <= self.gripper_servo_output <= 16):
            raise ConfigError(f"gripper_servo_output must be a servo output 1..16, got {self.gripper_servo_output!r}")
        if self.signing_key is not None:
            try:
                object.__setattr__(self, "signing_key", parse_signing_key(self.signing_key))
            except SigningKeyError as exc:
                raise ConfigError(str(exc)) from None
        if not (isinstance(self.signing_link_id, int) and 0 <= self.signing_link_id <= 255):
            raise ConfigError(f"signing_link_id must be 0..255, got {self.signing_link_id!r}")
        if not (isinstance(self.system_id, int) and 1 <= self.system_id <= 250):
            raise ConfigError(f"system id must be an integer in 1..250, got {self.system_id!r}")
        if self.autopilot not in AUTOPILOTS:
            raise ConfigError(f"autopilot must be one of {', '.join(AUTOPILOTS)}, got {self.autopilot!r}")
        if not (0.0 <= self.fail_prob <= 1.0):
            raise ConfigError(f"gripper failure probability must be in [0, 1], got {self.fail_prob!r}")
        if not (0.0 <= self.packet_loss_pct <= 100.0):
            raise ConfigError(f"packet loss must be a percentage in [0, 100], got {self.packet_loss_pct!r}")
        if self.gripper_ack not in ("outcome", "actuator"):
            raise ConfigError(f"gripper_ack must be 'outcome' or 'actuator', got {self.gripper_ack!r}")
        if not (math.isfinite(self.armable_after_s) and self.armable_after_s >= 0):
            raise ConfigError(f"armable_after_s must be >= 0 sim seconds, got {self.armable_after_s!r}")
        for name in ("speedup", "max_wall_rate_hz", "horizontal_speed_m_s", "climb_rate_m_s", "descent_rate_m_s",
                     "takeoff_alt_m", "battery_endurance_s", "protocol_timeout_wall_s", "max_speed_m_s",
                     "max_vertical_speed_m_s", "max_range_m", "max_altitude_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"{name} must be a positive number, got {v!r}")
        for start, dur in self.outages:
            if not (start >= 0 and dur > 0):
                raise ConfigError(f"an outage needs start >= 0 and duration > 0 sim seconds, got ({start}, {dur})")

"""The sans-IO mock vehicle: a MAVLink 2 multicopter state machine fed bytes and time.

:class:`MockVehicle` holds everything one simulated UAV is: kinematics, flight mode, gripper,
parameters, mission, faults. It performs no I/O and reads no clock. The driver hands it

- ``receive_bytes(datagram, now_s)``: one received UDP datagram (one or more MAVLink 1/2
  packets; a truncated packet at the end of a datagram is discarded), and
- ``tick(now_s)``: "time has passed"; call it at (or after) ``next_deadline()``,

and both return the datagrams to send (``list[bytes]``, one MAVLink 2 packet each). ``now_s``
is *sim time* in seconds (monotonic; the fleet's sim clock starts at 0). All physics and
telemetry rates are in sim time, so a driver running the clock K times faster than the wall
clock gets SITL's speed-factor behaviour. Two things are expressed in *wall* seconds and
converted with ``VehicleConfig.speedup``: the per-stream wall-rate caps and protocol timeouts
(mission item re-requests), because they protect the CPU and the peer, which live in wall time.

Identity: system id ``config.system_id``, component 1 (MAV_COMP_ID_AUTOPILOT1), MAV_TYPE_QUADROTOR.
Messages whose ``target_system`` is neither 0 (broadcast) nor this vehicle, or whose
``target_component`` is neither 0 nor 1, are ignored.

Frames and units: local NED metres around the site origin (= HOME_POSITION of every vehicle
of a fleet, also sent as GPS_GLOBAL_ORIGIN); global positions via :mod:`skymason.vehicles.geo`.

Commands (COMMAND_LONG and COMMAND_INT alike, each answered by one COMMAND_ACK):
ARM_DISARM (disarm in the air only with param2 = 21196), NAV_TAKEOFF (PX4: param7 AMSL or NaN
-> MIS_TAKEOFF_ALT; ArduPilot: param7 metres above home, GUIDED mode required), NAV_LAND,
NAV_RETURN_TO_LAUNCH (back to the *spawn point*, not the shared home), DO_SET_MODE,
DO_REPOSITION, MISSION_START, DO_SET_MISSION_CURRENT, DO_PAUSE_CONTINUE, DO_CHANGE_SPEED,
DO_GRIPPER (see :mod:`skymason.mock_autopilot.gripper`), REQUEST_MESSAGE, SET_MESSAGE_INTERVAL,
REQUEST_AUTOPILOT_CAPABILITIES, GET_HOME_POSITION, INJECT_FAILURE. Anything else gets
MAV_RESULT_UNSUPPORTED. A COMMAND_LONG with ``confirmation > 0`` identical (sender, command,
params) to the last executed one is a client resend: it gets the same ACK again and is not
executed twice (the answer is cached per (sender, command); requests for messages are
executed again, as what they ask for may have been lost too). COMMAND_INT has no
confirmation counter and is executed every time; the supported commands are safe to repeat
(GRAB while holding is a no-op).

Simplifications (documented on purpose): no pre-flight auto-disarm and no offboard-loss
failsafe (both would fire at high speed-ups with clients streaming in wall time); arming is
allowed in every mode but LAND/RTL; setpoints are positions only (velocity-only
SET_POSITION_TARGET messages are ignored).
"""

from __future__ import annotations

import math
import random
import struct
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from skymason.mock_autopilot.errors import ConfigError
from skymason.planner.geometry import Ned
from skymason.planner.separation import SeparationMonitor
from skymason.vehicles.geo import DEFAULT_HOME, GeoOrigin, LocalNed, global_to_ned, ned_to_global
from skymason.mock_autopilot.gripper import Gripper, GripperOutcome, GripperTolerances
from skymason.mock_autopilot.mission_protocol import GLOBAL_FRAMES, LOCAL_FRAMES, RELATIVE_ALT_FRAMES, MissionItem, MissionServer
from skymason.mock_autopilot.modes import Behavior, FlightMode, mode_table
from skymason.mock_autopilot.params import ParamStore, ardupilot_params, px4_params
from skymason.mock_autopilot.physics import ON_GROUND_TOLERANCE_M, Kinematics
from skymason.mock_autopilot.site import Site
from skymason.vehicles.site_protocol import SITE_REQUEST_PAYLOAD_TYPE, SITE_STATE_PAYLOAD_TYPE, encode_site_state_from_flags, pad_payload
from skymason.vehicles.signing import MavlinkSigner, SignatureVerifier, SigningKeyError, parse_signing_key

__all__ = ["VehicleConfig", "MockVehicle", "AUTOPILOTS", "DEFAULT_STREAMS", "FORCE_DISARM_MAGIC", "PROFILES",
           "GRASP_SENSOR_NAME"]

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
}
"""Telemetry streams: ``{msg_id: (rate_hz in sim time, max_wall_hz)}``. TUNNEL is the site state;
NAMED_VALUE_INT "GRASP" the grasp sensor (1: a brick is in the gripper, 0: none), as a
companion computer with a gripper sensor would report it; it is also sent right after every
gripper command's ACK."""

GRASP_SENSOR_NAME = "GRASP"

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

    def __post_init__(self) -> None:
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


class _Stream:
    __slots__ = ("msg_id", "interval", "due", "build", "cap_interval")

    def __init__(self, msg_id: int, interval: float, cap_interval: float, due: float, build: Any):
        self.msg_id = msg_id
        self.cap_interval = cap_interval
        self.interval = max(interval, cap_interval)
        self.due = due
        self.build = build


class MockVehicle:
    """One simulated multicopter speaking MAVLink 2 (sans-IO; see the module docstring).

    ``site`` is the construction site shared by the fleet; ``now_s`` the sim time of boot.
    ``wall_clock`` (Unix seconds, default :func:`time.time`) is read only for MAVLink 2
    signing timestamps, which the protocol defines in wall time.
    """

    def __init__(self, config: VehicleConfig, site: Site | None = None, *, now_s: float = 0.0,
                 wall_clock: Callable[[], float] = time.time):
        self.config = c = config
        self.system_id = c.system_id
        self.site = site if site is not None else Site([], (0.0, 0.0, 0.0))
        self.px4 = c.autopilot == "px4"
        self.home = GeoOrigin(*c.home)
        self.spawn = LocalNed(float(c.spawn[0]), float(c.spawn[1]), min(float(c.spawn[2]), 0.0))
        self._mav = M.MAVLink(None, srcSystem=c.system_id, srcComponent=M.MAV_COMP_ID_AUTOPILOT1)
        self._rx = M.MAVLink(None, srcSystem=c.system_id, srcComponent=M.MAV_COMP_ID_AUTOPILOT1)
        self._rx.robust_parsing = True
        self.kin = Kinematics(*self.spawn, horizontal_speed_m_s=c.horizontal_speed_m_s,
                              climb_rate_m_s=c.climb_rate_m_s, descent_rate_m_s=c.descent_rate_m_s)
        self.kin.max_speed_m_s = self.max_speed_m_s = max(c.max_speed_m_s, c.horizontal_speed_m_s)
        self.kin.max_vertical_m_s = self.max_vertical_m_s = max(c.max_vertical_speed_m_s, c.climb_rate_m_s,
                                                                c.descent_rate_m_s)
        self.kin.max_range_m = c.max_range_m
        self.kin.max_height_m = c.max_altitude_m
        # MAVLink 2 signing (VehicleConfig.signing_key): sign everything sent, verify everything heard
        self._signer: MavlinkSigner | None = None
        self._verifier: SignatureVerifier | None = None
        if c.signing_key is not None:
            self._signer = MavlinkSigner(self._mav, c.signing_key, link_id=c.signing_link_id, wall_clock=wall_clock)
            self._verifier = SignatureVerifier(c.signing_key, wall_clock=wall_clock)
        self.refused: dict[str, int] = {"INJECT_FAILURE": 0, "PARAM_SET": 0}
        """Privileged requests refused for their source (unsigned / not from a configured link)."""
        self.errors: dict[str, int] = {"handler": 0, "encode": 0, "build": 0}
        """Malformed input or output survived: a handler that raised on a message's fields, a
        message that did not pack (then clamped to its field ranges), a telemetry builder that raised."""
        self.last_datagram_valid = 0  # MAVLink packets accepted from the last datagram (signature checked)
        self.last_datagram_signed = 0  # ... of which validly signed
        self._src_trusted = True  # the message being handled comes from an authorised source
        self._src_signed = False
        self._gripper_rng = random.Random(f"mock_autopilot:{c.seed}:{c.system_id}:gripper")
        self._loss_rng = random.Random(f"mock_autopilot:{c.seed}:{c.system_id}:link")
        self._loss = c.packet_loss_pct / 100.0
        self.gripper = Gripper(self.site, c.system_id, fail_prob=c.fail_prob, rng=self._gripper_rng, tolerances=c.gripper)
        make = px4_params if self.px4 else ardupilot_params
        self.params = ParamStore(make(system_id=c.system_id, takeoff_alt_m=c.takeoff_alt_m,
                                      horizontal_speed_m_s=c.horizontal_speed_m_s, climb_rate_m_s=c.climb_rate_m_s,
                                      descent_rate_m_s=c.descent_rate_m_s), bytewise=self.px4)
        self.modes = mode_table(c.autopilot)
        self.mode: FlightMode = self.modes.initial
        self.armed = False
        self.crashed = False
        self._link_off = False
        self._silent_until = -math.inf
        self._outages = sorted((float(s), float(s) + float(d)) for s, d in c.outages)
        self._crash_at = math.inf if c.crash_at_s is None else float(c.crash_at_s)
        self._t0 = now_s
        self._t = now_s
        self.airspace: SeparationMonitor | None = None  # the fleet's separation monitor, if it watches
        self._air_t: float | None = None  # when the airspace last heard of this vehicle in the air
        self._out: list[bytes] = []
        self._pending: str | None = None  # fault to apply after the current output is flushed
        self.mission = MissionServer(self._mav, timeout_s=c.protocol_timeout_wall_s * c.speedup)
        self.mission_current = 0
        self._gripper_commands = 0
        self.mission_state = M.MISSION_STATE_NO_MISSION
        self._item_phase: str | None = None
        self._item_hold_until = math.inf
        self._item_accept = 0.3
        self._rtl_phase: str | None = None
        self._taking_off = False
        self._disarm_at = math.inf
        self._setpoint: tuple[float, float, float, float | None] | None = None
        self._cmd_cache: dict[tuple[tuple[int, int], int], tuple[tuple, int, float]] = {}
        self._cmd_cache_s = max(60.0, 10.0 * c.speedup)
        self._flight_time_s = 0.0
        self._apply_params()
        self._reported = (self.armed, self.mode.custom_mode, self.landed_state)
        self._site_cache: tuple[int, list[tuple[int, bytes]]] = (-1, [])
        self._init_messages()
        self._init_streams(now_s)

    # ================================================================ public API ====
    @property
    def position(self) -> LocalNed:
        """Current local NED position of the gripper/vehicle, metres."""
        k = self.kin
        return LocalNed(k.north, k.east, k.down)

    @property
    def holding_brick(self) -> bool:
        return self.gripper.holding

    @property
    def landed_state(self) -> int:
        """MAV_LANDED_STATE now."""
        k = self.kin
        target_above = k.td < -ON_GROUND_TOLERANCE_M
        if k.on_ground:
            return M.MAV_LANDED_STATE_TAKEOFF if (self.armed and target_above) else M.MAV_LANDED_STATE_ON_GROUND
        if self._taking_off:
            return M.MAV_LANDED_STATE_TAKEOFF
        if self.armed and not target_above and k.vd > 0:
            return M.MAV_LANDED_STATE_LANDING
        return M.MAV_LANDED_STATE_IN_AIR

    def is_silent(self, now_s: float) -> bool:
        """True while the vehicle sends nothing and hears nothing (crash, outage, link failure)."""
        return self.crashed or self._link_off or now_s < self._silent_until

    def crash(self, now_s: float | None = None) -> None:
        """Crash now: fall to the ground, lose any brick, stay silent for good."""
        if self.crashed:
            return
        self.crashed = True
        self.armed = False
        self.kin.down = self.kin.td = 0.0
        self.kin.hold()
        self.gripper.lose_brick()

    def start_outage(self, now_s: float, duration_s: float) -> None:
        """Go silent (both directions) for ``duration_s`` sim seconds from ``now_s``; the vehicle keeps flying."""
        if duration_s <= 0:
            raise ConfigError(f"outage duration must be positive, got {duration_s!r}")
        self._silent_until = max(self._silent_until, now_s + duration_s)

    @property
    def signing(self) -> bool:
        """True if MAVLink 2 signing is on (``VehicleConfig.signing_key``)."""
        return self._verifier is not None

    @property
    def signing_stats(self) -> dict[str, int]:
        """Verdicts on the packets heard with signing on: ``ok``, and the rejected ``unsigned``,
        ``bad_signature``, ``replayed`` and ``stale`` (all 0 with signing off)."""
        if self._verifier is None:
            return {k: 0 for k in ("ok", "unsigned", "bad_signature", "replayed", "stale")}
        return dict(self._verifier.stats)

    def receive_bytes(self, data: bytes, now_s: float, *, from_link: bool = True) -> list[bytes]:
        """Handle one received datagram at sim time ``now_s``; returns the datagrams to send.

        ``from_link``: the datagram came from an address this vehicle's links are configured
        for (its client or ground-station link; the UDP driver tells). Without signing, only
        such datagrams may write parameters or (with ``allow_fault_injection``) inject
        failures. With signing, only validly signed packets are handled at all, and they may.
        After the call, :attr:`last_datagram_valid` / :attr:`last_datagram_signed` count the
        datagram's accepted (and signed) MAVLink packets.
        """
        self.last_datagram_valid = self.last_datagram_signed = 0
        self._advance(now_s)
        if self.is_silent(now_s):
            self._out.clear()
            return []
        if self._loss and self._loss_rng.random() < self._loss:
            return self._flush(now_s)
        verifier = self._verifier
        for msg in self._parse(data):
            if verifier is not None:
                if verifier.check(msg) != "ok":
                    continue  # unsigned, badly signed, replayed or stale: dropped (counted)
                self.last_datagram_signed += 1
            self.last_datagram_valid += 1
            self._src_signed = verifier is not None
            self._src_trusted = self._src_signed or (verifier is None and from_link)
            try:
                self._handle(msg, now_s)
            except Exception:  # a malformed field in a well-formed packet: ignore the message
                self.errors["handler"] += 1
                continue
        self._src_trusted, self._src_signed = True, False
        return self._flush(now_s)

    def tick(self, now_s: float) -> list[bytes]:
        """Advance to sim time ``now_s``; returns due telemetry and events as datagrams.

        Never raises on the vehicle's own state: a telemetry builder that fails is counted
        (:attr:`errors`) and the other streams go on."""
        self._advance(now_s)
        if self.airspace is not None:
            self._report_airspace(now_s)
        for msg in self.mission.poll(now_s):
            self._emit(msg)
        for s in self._streams:
            if s.due <= now_s:
                try:
                    s.build()
                except Exception:
                    self.errors["build"] += 1
                s.due += s.interval
                if s.due <= now_s:
                    s.due = now_s + s.interval
        if self.is_silent(now_s):
            self._out.clear()
            return []
        return self._flush(now_s)

    def next_deadline(self) -> float:
        """Sim time at which :meth:`tick` should next be called (``inf`` once crashed)."""
        if self.crashed:
            return math.inf
        d = min(s.due for s in self._streams)
        d = min(d, self._disarm_at, self._crash_at, self.mission.deadline(), self._item_hold_until)
        if self._outages:
            d = min(d, self._outages[0][0])
        if self.armed and not self.kin.at_target():
            d = min(d, self._t + self.kin.time_to_target())
        return d

    def set_message_rate(self, msg_id: int, rate_hz: float | None) -> bool:
        """Set the sim-time rate of stream ``msg_id`` (``None`` = default, 0 = off); False if not a stream."""
        if rate_hz is not None and not math.isfinite(rate_hz):
            return False
        for s in self._streams:
            if s.msg_id == msg_id:
                if rate_hz is None:
                    rate_hz = DEFAULT_STREAMS[msg_id][0]
                if rate_hz <= 0:
                    s.interval = s.due = math.inf
                else:
                    s.interval = max(1.0 / rate_hz, s.cap_interval)
                    s.due = min(s.due, self._t + s.interval)
                return True
        return False

    # ================================================================ internals ====
    def _apply_params(self) -> None:
        p = self.params
        k = self.kin
        c = self.config

        def get(key: str, default: float, lo: float, hi: float) -> float:  # clamped to the vehicle's limits
            v = p.semantic(key)
            v = v if (v is not None and math.isfinite(v) and v) else default
            return max(lo, min(hi, v))

        k.horizontal_speed_m_s = get("horizontal_speed_m_s", c.horizontal_speed_m_s, 0.05, self.max_speed_m_s)
        k.climb_rate_m_s = get("climb_rate_m_s", c.climb_rate_m_s, 0.05, self.max_vertical_m_s)
        k.descent_rate_m_s = get("descent_rate_m_s", c.descent_rate_m_s, 0.05, self.max_vertical_m_s)
        self.takeoff_alt_m = get("takeoff_alt_m", c.takeoff_alt_m, 0.5, c.max_altitude_m)
        self.rtl_alt_m = get("rtl_alt_m", 5.0, 1.0, c.max_altitude_m)
        self.acceptance_radius_m = get("acceptance_radius_m", 0.3, 0.05, 1000.0)
        self.disarm_delay_s = get("disarm_delay_s", 0.0, 0.0, 3600.0)

    def _emit(self, msg: Any) -> None:
        mav = self._mav
        if self._signer is not None:
            self._signer.stamp(self._verifier._timestamp if self._verifier is not None else 0)
        try:
            buf = msg.pack(mav)
        except (struct.error, OverflowError, ValueError, TypeError):
            # a value out of its field's range (a runaway state): send it clamped, never raise
            self.errors["encode"] += 1
            try:
                _clamp_fields(msg)
                buf = msg.pack(mav)
            except Exception:
                return
        mav.seq = (mav.seq + 1) & 0xFF
        self._out.append(buf)

    def _flush(self, now_s: float) -> list[bytes]:
        self._report_changes()
        out = self._out
        self._out = []
        if self._loss:
            rnd = self._loss_rng.random
            out = [b for b in out if rnd() >= self._loss]
        if self._pending is not None:
            fault, self._pending = self._pending, None
            if fault == "crash":
                self.crash(now_s)
            elif fault == "link_off":
                self._link_off = True
        return out

    def _report_changes(self) -> None:
        state = (self.armed, self.mode.custom_mode, self.landed_state)
        if state != self._reported:
            self._reported = state
            self._build_heartbeat()
            self._build_ext_sys_state()

    def _parse(self, data: bytes) -> list[Any]:
        rx = self._rx
        rx.buf = bytearray()
        rx.buf_index = 0
        rx.expected_length = M.HEADER_LEN_V1 + 2
        rx.have_prefix_error = False
        msgs: list[Any] = []
        chunk: bytes = bytes(data)
        for _ in range(256):
            try:
                m = rx.parse_char(chunk)
            except Exception:  # pymavlink raises assorted errors on hostile input
                break
            chunk = b""
            if m is None:
                break
            if m.get_type() != "BAD_DATA":
                msgs.append(m)
        return msgs

    # -------------------------------------------------------------- time & physics --
    def _advance(self, now_s: float) -> None:
        dt = now_s - self._t
        if dt <= 0 or self.crashed:
            if self.crashed:
                self._t = max(self._t, now_s)
            return
        # scheduled faults
        if now_s >= self._crash_at:
            self._crash_at = math.inf
            self._step(max(0.0, dt))
            self._t = now_s
            self.crash(now_s)
            return
        while self._outages and self._outages[0][0] <= now_s:
            start, end = self._outages.pop(0)
            self._silent_until = max(self._silent_until, end)
        remaining = dt
        for _ in range(16):
            step = remaining
            if self.armed and not self.kin.at_target():
                step = min(step, max(self.kin.time_to_target(), 1e-6))
            self._step(step)
            self._t += step
            remaining -= step
            self._logic(self._t)
            if remaining <= 1e-9:
                break
        self._step(max(0.0, remaining))
        self._t = now_s
        self._logic(now_s)

    def _report_airspace(self, now_s: float) -> None:
        """Tell the fleet's separation monitor where the vehicle went since the last tick
        (the vehicle body, not the gripper); on the ground or crashed it is out of the air."""
        air = self.airspace
        k = self.kin
        if self.crashed or k.on_ground:
            if self._air_t is not None:
                air.remove(self.system_id, now_s)
                self._air_t = None
            return
        p = Ned(k.north, k.east, k.down)
        if self._air_t is None:
            air.place(self.system_id, now_s, p)
        else:
            air.move(self.system_id, self._air_t, p, now_s)
        self._air_t = now_s

    def _step(self, dt: float) -> None:
        if dt <= 0:
            return
        self.kin.step(dt, self.armed)
        if self.armed:
            self._flight_time_s += dt

    def _logic(self, now_s: float) -> None:
        if now_s >= self._disarm_at:
            self._disarm_at = math.inf
            self._disarm(auto=True)
        if not self.armed:
            return
        b = self.mode.behavior
        k = self.kin
        if self._taking_off and k.at_target(0.01):
            self._taking_off = False
            if b is Behavior.TAKEOFF:
                self._statustext(M.MAV_SEVERITY_INFO, "Takeoff complete")
                self._set_mode(self.modes.hold)
        if b is Behavior.MISSION:
            self._mission_logic(now_s)
        elif b is Behavior.LAND:
            self._touchdown_check(now_s)
        elif b is Behavior.RTL:
            self._rtl_logic(now_s)

    def _touchdown_check(self, now_s: float) -> bool:
        k = self.kin
        if k.on_ground and k.td >= -ON_GROUND_TOLERANCE_M:
            if math.isinf(self._disarm_at):
                self._disarm_at = now_s + self.disarm_delay_s
            return True
        return False

    def _rtl_logic(self, now_s: float) -> bool:
        """Advance the RTL sequence (climb, transit over the spawn point, land); True when landed."""
        k = self.kin
        if self._rtl_phase is None:
            self._rtl_phase = "climb"
            k.set_target(k.north, k.east, min(k.down, -self.rtl_alt_m))
        if self._rtl_phase == "climb" and k.at_target(0.01):
            self._rtl_phase = "transit"
            k.set_target(self.spawn.north_m, self.spawn.east_m, k.down)
        if self._rtl_phase == "transit" and k.at_target(0.01):
            self._rtl_phase = "descend"
            k.set_target(self.spawn.north_m, self.spawn.east_m, 0.0)
        if self._rtl_phase == "descend":
            return self._touchdown_check(now_s)
        return False

    # ------------------------------------------------------------------- modes ------
    def _set_mode(self, mode: FlightMode) -> int:
        """Switch to ``mode``; returns a MAV_RESULT."""
        b = mode.behavior
        if b is Behavior.MISSION and not self.mission.items:
            self._statustext(M.MAV_SEVERITY_WARNING, "Mission mode denied: no mission")
            return M.MAV_RESULT_DENIED
        prev = self.mode
        self.mode = mode
        k = self.kin
        self._rtl_phase = None
        if b is not Behavior.LAND and b is not Behavior.RTL:
            self._disarm_at = math.inf if self.armed else self._disarm_at
        if prev.behavior is Behavior.MISSION and b is not Behavior.MISSION and self.mission_state == M.MISSION_STATE_ACTIVE:
            self.mission_state = M.MISSION_STATE_PAUSED
            self._item_phase = None
            self._item_hold_until = math.inf
        if b is Behavior.HOLD:
            if self.armed:
                k.hold()
            self._taking_off = False
        elif b is Behavior.SETPOINT:
            if self.px4 and self._setpoint is not None and self.armed:
                n, e, d, yaw = self._setpoint
                k.set_target(n, e, d, yaw)
            elif self.armed and prev is not mode:
                k.hold()
        elif b is Behavior.LAND:
            self._taking_off = False
            if self.armed:
                k.set_target(k.north, k.east, 0.0)
        elif b is Behavior.RTL:
            self._taking_off = False
            if self.armed:
                self._rtl_logic(self._t)
        elif b is Behavior.MISSION:
            if self.mission_state in (M.MISSION_STATE_COMPLETE,) or self.mission_current >= len(self.mission.items):
                self.mission_current = 0
            self.mission_state = M.MISSION_STATE_ACTIVE
            self._item_phase = None
            self._build_mission_current()
            if self.armed:
                self._mission_logic(self._t)
        if prev is not mode:
            self._statustext(M.MAV_SEVERITY_INFO, f"Mode {mode.name}")
        return M.MAV_RESULT_ACCEPTED

    def _prearm_ok(self) -> bool:
        return self._t - self._t0 >= self.config.armable_after_s

    def _arm(self) -> int:
        if self.armed:
            return M.MAV_RESULT_ACCEPTED
        if not self._prearm_ok():
            self._statustext(M.MAV_SEVERITY_CRITICAL, "Preflight Fail: estimator not ready")
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        if self.mode.behavior in (Behavior.LAND, Behavior.RTL):
            self._statustext(M.MAV_SEVERITY_CRITICAL, f"Arming denied: mode {self.mode.name} is not armable")
            return M.MAV_RESULT_DENIED
        self.armed = True
        self._disarm_at = math.inf
        self.kin.hold()
        self._statustext(M.MAV_SEVERITY_INFO, "Armed")
        if self.mode.behavior is Behavior.MISSION:
            self._mission_logic(self._t)
        return M.MAV_RESULT_ACCEPTED

    def _disarm(self, *, auto: bool = False, force: bool = False) -> int:
        if not self.armed:
            return M.MAV_RESULT_ACCEPTED
        if not self.kin.on_ground and not force:
            self._statustext(M.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
            return M.MAV_RESULT_DENIED
        self.armed = False
        self._taking_off = False
        self._disarm_at = math.inf
        if not self.kin.on_ground:  # forced disarm in the air: it falls
            self.kin.down = 0.0
            self.gripper.lose_brick()
        self.kin.hold()
        self._statustext(M.MAV_SEVERITY_INFO, "Disarmed (landed)" if auto else "Disarmed")
        if auto and self.px4 and self.mode.behavior in (Behavior.LAND, Behavior.RTL):
            self._set_mode(self.modes.hold)
        return M.MAV_RESULT_ACCEPTED

    # ----------------------------------------------------------------- mission ------
    def _mission_changed(self) -> None:
        self.mission.changed = False
        self.mission_current = 0
        self._item_phase = None
        self._item_hold_until = math.inf
        self.mission_state = M.MISSION_STATE_NOT_STARTED if self.mission.items else M.MISSION_STATE_NO_MISSION
        if self.mode.behavior is Behavior.MISSION:
            if self.mission.items:
                self.mission_state = M.MISSION_STATE_ACTIVE
            else:
                self._set_mode(self.modes.hold)
        self._build_mission_current()

    def _item_target(self, item: MissionItem) -> tuple[float, float, float]:
        """Local NED target of ``item``; missing coordinates keep the current ones."""
        k = self.kin
        n, e, d = k.north, k.east, k.down
        if item.frame in LOCAL_FRAMES:
            if item.has_position():
                n, e = item.x / 1e4, item.y / 1e4
            if math.isfinite(item.z):
                d = item.z
            return n, e, d
        if item.has_position():
            n, e, _ = global_to_ned(self.home, item.x / 1e7, item.y / 1e7, self.home.alt_m)
        if math.isfinite(item.z):
            if item.frame in GLOBAL_FRAMES:
                d = self.home.alt_m - item.z
            elif item.frame in RELATIVE_ALT_FRAMES:
                d = -item.z
        return n, e, d

    def _mission_reached(self, seq: int) -> None:
        self._emit(self._mav.mission_item_reached_encode(seq))

    def _mission_logic(self, now_s: float) -> None:
        items = self.mission.items
        if self.mission_state != M.MISSION_STATE_ACTIVE:
            return
        k = self.kin
        for _ in range(len(items) + 2):
            cur = self.mission_current
            if cur >= len(items):
                self.mission_state = M.MISSION_STATE_COMPLETE
                self.mission_current = max(0, len(items) - 1)
                self._item_phase = None
                self._build_mission_current()
                self._statustext(M.MAV_SEVERITY_INFO, "Mission finished")
                return
            item = items[cur]
            if not self.px4 and cur == 0:  # ArduPilot: item 0 is home
                self._advance_item()
                continue
            cmd = item.command
            if self._item_phase is None:
                if not self.armed:
                    return
                if cmd == M.MAV_CMD_NAV_TAKEOFF:
                    _, _, d = self._item_target(item)
                    if not (math.isfinite(item.z) and d < -ON_GROUND_TOLERANCE_M):
                        d = -self.takeoff_alt_m
                    k.set_target(k.north, k.east, min(d, k.down))
                    self._taking_off = True
                    self._item_accept = 0.05
                    self._item_phase = "fly"
                elif cmd in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME, M.MAV_CMD_NAV_LOITER_UNLIM):
                    n, e, d = self._item_target(item)
                    k.set_target(n, e, d, math.radians(item.param4) if cmd == M.MAV_CMD_NAV_WAYPOINT and math.isfinite(item.param4) else None)
                    acc = item.param2 if cmd == M.MAV_CMD_NAV_WAYPOINT else 0.0
                    self._item_accept = acc if (math.isfinite(acc) and acc > 0) else self.acceptance_radius_m
                    self._item_phase = "fly"
                elif cmd == M.MAV_CMD_NAV_LAND:
                    n, e, _ = self._item_target(item) if item.has_position() else (k.north, k.east, 0.0)
                    k.set_target(n, e, k.down)
                    self._item_accept = 0.01
                    self._item_phase = "transit"
                elif cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                    self._rtl_phase = None
                    self._item_phase = "rtl"
                    self._rtl_logic(now_s)
                else:
                    self._do_item(item, now_s)
                    self._mission_reached(cur)
                    self._advance_item()
                    continue
                self._build_mission_current()
            # progress of a started navigation item
            phase = self._item_phase
            done = False
            if phase == "fly" and k.distance_to_target() <= self._item_accept + 1e-9:
                if cmd == M.MAV_CMD_NAV_LOITER_UNLIM:
                    return
                hold = item.param1 if cmd in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_LOITER_TIME) else 0.0
                if hold and math.isfinite(hold) and hold > 0:
                    self._item_phase = "hold"
                    self._item_hold_until = now_s + hold
                else:
                    done = True
            elif phase == "hold" and now_s >= self._item_hold_until - 1e-9:
                done = True
            elif phase == "transit" and k.at_target(0.01):
                self._item_phase = "descend"
                k.set_target(k.north, k.east, 0.0)
            elif phase == "descend":
                done = self._touchdown_check(now_s)
            elif phase == "rtl":
                done = self._rtl_logic(now_s)
            if not done:
                return
            self._taking_off = False
            self._item_hold_until = math.inf
            self._mission_reached(cur)
            self._advance_item()

    def _advance_item(self) -> None:
        self.mission_current += 1
        self._item_phase = None
        self._rtl_phase = None
        self._build_mission_current()

    def _do_item(self, item: MissionItem, now_s: float) -> None:
        if item.command == M.MAV_CMD_DO_GRIPPER:
            self._gripper(item.param2, now_s)
        elif item.command == M.MAV_CMD_DO_CHANGE_SPEED:
            self._change_speed(item.param1, item.param2)

    # ---------------------------------------------------------------- handlers ------
    def _targets_me(self, msg: Any) -> bool:
        ts = getattr(msg, "target_system", 0)
        if ts not in (0, self.system_id):
            return False
        tc = getattr(msg, "target_component", 0)
        return tc in (0, M.MAV_COMP_ID_AUTOPILOT1)

    def _handle(self, msg: Any, now_s: float) -> None:
        t = msg.get_type()
        if t == "HEARTBEAT" or t == "COMMAND_ACK":
            return
        if not self._targets_me(msg):
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if t == "COMMAND_LONG":
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            # a resend (confirmation > 0) of the command last executed for this (sender, command)
            # with the same parameters: its ACK was lost; answer it again, do not execute twice
            ckey = (src, msg.command)
            cached = self._cmd_cache.get(ckey) if msg.command not in _ANSWER_AGAIN else None
            if (msg.confirmation > 0 and cached is not None and _same_params(cached[0], p)
                    and now_s - cached[2] <= self._cmd_cache_s):
                self._cmd_cache[ckey] = (cached[0], cached[1], now_s)
                self._ack(msg.command, cached[1], src)
                return
            result = self._command(msg.command, p, M.MAV_FRAME_GLOBAL, False, src, now_s)
            self._cmd_cache.pop(ckey, None)
            self._cmd_cache[ckey] = (p, result, now_s)
            if len(self._cmd_cache) > 64:
                self._cmd_cache.pop(next(iter(self._cmd_cache)))
        elif t == "COMMAND_INT":
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
            self._command(msg.command, p, msg.frame, True, src, now_s)
        elif t == "SET_POSITION_TARGET_LOCAL_NED":
            self._setpoint_local(msg)
        elif t == "SET_POSITION_TARGET_GLOBAL_INT":
            self._setpoint_global(msg)
        elif t.startswith("MISSION_"):
            if t == "MISSION_SET_CURRENT":
                self._set_mission_current(msg.seq)
                return
            for out in self.mission.handle(msg, src, now_s):
                self._emit(out)
            if self.mission.changed:
                self._mission_changed()
        elif t == "PARAM_REQUEST_LIST":
            for i in range(len(self.params)):
                self._param_value(i)
        elif t == "PARAM_REQUEST_READ":
            idx = msg.param_index if msg.param_index >= 0 else self.params.index_of(_param_name(msg.param_id))
            if idx is not None and 0 <= idx < len(self.params):
                self._param_value(idx)
        elif t == "PARAM_SET":
            name = _param_name(msg.param_id)
            if name in self.params:
                if not self._src_trusted:  # unsigned from an address the links are not configured for
                    self.refused["PARAM_SET"] += 1
                elif math.isfinite(msg.param_value):
                    self.params.set_from_wire(name, msg.param_value, msg.param_type)
                    self._apply_params()
                self._param_value(self.params.index_of(name))  # the value now (unchanged if refused)
        elif t == "SET_MODE":
            mode = self.modes.from_custom_mode(msg.custom_mode)
            result = M.MAV_RESULT_DENIED if mode is None else self._set_mode(mode)
            self._ack(M.MAVLINK_MSG_ID_SET_MODE, result, src)
        elif t == "TUNNEL":
            if msg.payload_type == SITE_REQUEST_PAYLOAD_TYPE:
                self._build_site_state()
        elif t == "TIMESYNC":
            if msg.tc1 == 0:
                self._emit(self._mav.timesync_encode(int(now_s * 1e9), msg.ts1))
        # REQUEST_DATA_STREAM and everything else: ignored (streams run anyway)

    def _ack(self, command: int, result: int, src: tuple[int, int]) -> None:
        self._emit(self._mav.command_ack_encode(command, result, 0, 0, src[0], src[1]))

    def _command(self, cmd: int, p: tuple, frame: int, is_int: bool, src: tuple[int, int], now_s: float) -> int:
        """Execute one command and send its ACK; returns the MAV_RESULT.

        A command with an infinite parameter (no MAVLink command means anything by one), or
        whose parameters its handler cannot use (NaN where a number is needed...), is DENIED."""
        after: list[Any] = []
        handler = self._commands.get(cmd)
        if handler is None:
            result = M.MAV_RESULT_UNSUPPORTED
        elif any(isinstance(v, float) and math.isinf(v) for v in p):
            result = M.MAV_RESULT_DENIED
        else:
            try:
                result = handler(p, frame, is_int, now_s, after)
            except (ValueError, OverflowError, TypeError, IndexError):
                self.errors["handler"] += 1
                result, after = M.MAV_RESULT_DENIED, []
        self._ack(cmd, result, src)
        for fn in after:
            fn()
        return result

    def _cmd_arm(self, p, frame, is_int, now_s, after) -> int:
        if p[0] >= 0.5:
            return self._arm()
        return self._disarm(force=int(p[1]) == FORCE_DISARM_MAGIC)

    def _cmd_takeoff(self, p, frame, is_int, now_s, after) -> int:
        if not self.armed:
            self._statustext(M.MAV_SEVERITY_CRITICAL, "Takeoff denied: disarmed")
            return M.MAV_RESULT_DENIED
        k = self.kin
        alt = p[6]
        if self.px4:
            height = (alt - self.home.alt_m) if (math.isfinite(alt) and alt != 0) else self.takeoff_alt_m
        else:
            if self.mode.behavior is not Behavior.SETPOINT:
                self._statustext(M.MAV_SEVERITY_CRITICAL, "Takeoff requires GUIDED mode")
                return M.MAV_RESULT_FAILED
            height = alt if (math.isfinite(alt) and alt > 0) else self.takeoff_alt_m
        if self.config.takeoff_to_param:
            height = self.takeoff_alt_m
        height = max(0.5, height)
        if self.px4:
            self._set_mode(self.modes.takeoff)
        yaw = math.radians(p[3]) if math.isfinite(p[3]) else None
        k.set_target(k.north, k.east, -height, yaw)
        self._taking_off = True
        return M.MAV_RESULT_ACCEPTED

    def _cmd_land(self, p, frame, is_int, now_s, after) -> int:
        return self._set_mode(self.modes.land)

    def _cmd_rtl(self, p, frame, is_int, now_s, after) -> int:
        if not self.armed:
            return M.MAV_RESULT_DENIED
        return self._set_mode(self.modes.rtl)

    def _cmd_set_mode(self, p, frame, is_int, now_s, after) -> int:
        if not (int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED):
            return M.MAV_RESULT_UNSUPPORTED
        mode = self.modes.from_command(p[1], p[2])
        if mode is None:
            return M.MAV_RESULT_DENIED
        if self.config.modes_need_arming and not self.armed and mode is not self.mode:
            self._statustext(M.MAV_SEVERITY_CRITICAL, f"Mode {mode.name} denied: disarmed")
            return M.MAV_RESULT_DENIED
        return self._set_mode(mode)

    def _global_point(self, p: tuple, frame: int, is_int: bool) -> tuple[float, float, float]:
        """Local NED of a command's position (x/y/z = lat/lon/alt); missing values keep the current ones."""
        k = self.kin
        n, e, d = k.north, k.east, k.down
        if is_int:
            have_xy = p[4] != _INT32_MAX and p[5] != _INT32_MAX and not (p[4] == 0 and p[5] == 0)
            lat, lon = p[4] / 1e7, p[5] / 1e7
        else:
            have_xy = math.isfinite(p[4]) and math.isfinite(p[5]) and not (p[4] == 0 and p[5] == 0)
            lat, lon = p[4], p[5]
        if have_xy:
            n, e, _ = global_to_ned(self.home, lat, lon, self.home.alt_m)
        z = p[6]
        if math.isfinite(z):
            d = -z if frame in RELATIVE_ALT_FRAMES else self.home.alt_m - z
        return n, e, d

    def _cmd_reposition(self, p, frame, is_int, now_s, after) -> int:
        if not self.armed:
            return M.MAV_RESULT_DENIED
        if is_int and frame not in GLOBAL_FRAMES and frame not in RELATIVE_ALT_FRAMES:
            return M.MAV_RESULT_UNSUPPORTED
        n, e, d = self._global_point(p, frame, is_int)
        if not (math.isfinite(n) and math.isfinite(e) and math.isfinite(d)):
            return M.MAV_RESULT_DENIED
        self._set_mode(self.modes.reposition)
        self.kin.speed_override_m_s = min(p[0], self.max_speed_m_s) if (math.isfinite(p[0]) and p[0] > 0) else None
        self.kin.set_target(n, e, d, p[3] if math.isfinite(p[3]) else None)
        self._taking_off = False
        return M.MAV_RESULT_ACCEPTED

    def _cmd_mission_start(self, p, frame, is_int, now_s, after) -> int:
        items = self.mission.items
        if not items:
            return M.MAV_RESULT_DENIED
        first = p[0]
        if math.isfinite(first) and 0 <= first < len(items):
            self.mission_current = int(first)
        elif self.mission_state == M.MISSION_STATE_COMPLETE:
            self.mission_current = 0
        self.mission_state = M.MISSION_STATE_ACTIVE
        self._item_phase = None
        return self._set_mode(self.modes.mission)

    def _set_mission_current(self, seq: int) -> bool:
        if not 0 <= seq < len(self.mission.items):
            return False
        self.mission_current = seq
        self._item_phase = None
        self._item_hold_until = math.inf
        if self.mission_state == M.MISSION_STATE_COMPLETE:
            self.mission_state = M.MISSION_STATE_ACTIVE if self.mode.behavior is Behavior.MISSION else M.MISSION_STATE_PAUSED
        self._build_mission_current()
        return True

    def _cmd_set_current(self, p, frame, is_int, now_s, after) -> int:
        return M.MAV_RESULT_ACCEPTED if self._set_mission_current(int(p[0])) else M.MAV_RESULT_DENIED

    def _cmd_pause_continue(self, p, frame, is_int, now_s, after) -> int:
        if int(p[0]) == 0:
            return self._set_mode(self.modes.hold)
        return self._set_mode(self.modes.mission)

    def _change_speed(self, kind: float, speed: float) -> bool:
        """DO_CHANGE_SPEED: speeds clamped to the vehicle's limits; False if refused (NaN, inf)."""
        if not (math.isfinite(speed) and math.isfinite(kind)):
            return False
        if speed <= 0:
            if speed == -2:
                self.kin.speed_override_m_s = None
            return True
        if int(kind) == 2:
            self.kin.climb_rate_m_s = min(speed, self.max_vertical_m_s)
        elif int(kind) == 3:
            self.kin.descent_rate_m_s = min(speed, self.max_vertical_m_s)
        else:
            self.kin.speed_override_m_s = min(speed, self.max_speed_m_s)
        return True

    def _cmd_change_speed(self, p, frame, is_int, now_s, after) -> int:
        return M.MAV_RESULT_ACCEPTED if self._change_speed(p[0], p[1]) else M.MAV_RESULT_DENIED

    def _gripper(self, action: float, now_s: float) -> int:
        k = self.kin
        res = self.gripper.command(action, k.north, k.east, k.down + self.config.gripper_offset_m, now_s)
        oc = res.outcome
        sev = M.MAV_SEVERITY_INFO if oc.mav_result == M.MAV_RESULT_ACCEPTED else M.MAV_SEVERITY_WARNING
        where = f" (brick {res.brick_id})" if res.brick_id is not None else ""
        self._statustext(sev, f"Gripper: {oc.text}{where}")
        if oc is GripperOutcome.PLACED or oc is GripperOutcome.DROPPED_ON_FILLED:
            self._build_site_state()
        return oc.mav_result

    def _cmd_gripper(self, p, frame, is_int, now_s, after) -> int:
        self._gripper_commands += 1
        lie = self._gripper_commands == self.config.grasp_sensor_lies_at
        after.append(self._build_lying_grasp if lie else self._build_grasp)  # the sensor reports right after the ACK
        r = self._gripper(p[1], now_s)
        return M.MAV_RESULT_ACCEPTED if self.config.gripper_ack == "actuator" else r

    def _build_grasp(self, lie: bool = False) -> None:
        held = self.gripper.holding != lie
        self._emit(M.MAVLink_named_value_int_message(self._time_boot_ms(), GRASP_SENSOR_NAME.encode(), int(held)))

    def _build_lying_grasp(self) -> None:
        self._build_grasp(lie=True)

    def _cmd_request_message(self, p, frame, is_int, now_s, after) -> int:
        build = self._builders.get(int(p[0]))
        if build is None:
            return M.MAV_RESULT_UNSUPPORTED
        after.append(build)
        return M.MAV_RESULT_ACCEPTED

    def _cmd_capabilities(self, p, frame, is_int, now_s, after) -> int:
        after.append(self._build_autopilot_version)
        return M.MAV_RESULT_ACCEPTED

    def _cmd_home(self, p, frame, is_int, now_s, after) -> int:
        after.append(self._build_home)
        return M.MAV_RESULT_ACCEPTED

    def _cmd_set_home(self, p, frame, is_int, now_s, after) -> int:
        self._statustext(M.MAV_SEVERITY_WARNING, "Home is fixed at the site origin")
        return M.MAV_RESULT_DENIED

    def _cmd_message_interval(self, p, frame, is_int, now_s, after) -> int:
        if not (math.isfinite(p[0]) and math.isfinite(p[1])):
            return M.MAV_RESULT_DENIED
        msg_id, interval_us = int(p[0]), p[1]
        rate = None if interval_us == 0 else (0.0 if interval_us < 0 else 1e6 / interval_us)
        return M.MAV_RESULT_ACCEPTED if self.set_message_rate(msg_id, rate) else M.MAV_RESULT_UNSUPPORTED

    def _cmd_inject_failure(self, p, frame, is_int, now_s, after) -> int:
        # signed (signing on), or opted in and from a configured link address (signing off)
        if not (self._src_signed or (self.config.allow_fault_injection and self._src_trusted)):
            self.refused["INJECT_FAILURE"] += 1
            self._statustext(M.MAV_SEVERITY_WARNING, "Failure injection denied: unauthorised source")
            return M.MAV_RESULT_DENIED
        if not self.params.semantic("failure_injection_enabled") and "SYS_FAILURE_EN" in self.params:
            return M.MAV_RESULT_DENIED
        unit, ftype = int(p[0]), int(p[1])
        if unit not in (M.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL, M.FAILURE_UNIT_SYSTEM_MOTOR):
            return M.MAV_RESULT_UNSUPPORTED
        if ftype == M.FAILURE_TYPE_OK:
            return M.MAV_RESULT_ACCEPTED
        if ftype != M.FAILURE_TYPE_OFF:
            return M.MAV_RESULT_UNSUPPORTED
        self._pending = "link_off" if unit == M.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL else "crash"
        return M.MAV_RESULT_ACCEPTED

    # --------------------------------------------------------------- setpoints ------
    def _apply_setpoint(self, n: float, e: float, d: float, yaw: float | None) -> None:
        self._setpoint = (n, e, d, yaw)
        if self.mode.behavior is Behavior.SETPOINT and self.armed:
            self.kin.speed_override_m_s = None
            self.kin.set_target(n, e, d, yaw)
            self._taking_off = False

    def _setpoint_local(self, msg: Any) -> None:
        mask = msg.type_mask
        if mask & 0b111 == 0b111:
            return  # velocity/acceleration-only setpoints are not supported
        k = self.kin
        f = msg.coordinate_frame
        x = msg.x if not mask & 1 else 0.0
        y = msg.y if not mask & 2 else 0.0
        z = msg.z if not mask & 4 else 0.0
        yaw = None if mask & 1024 else msg.yaw
        if f == M.MAV_FRAME_LOCAL_NED:
            n = k.north if mask & 1 else x
            e = k.east if mask & 2 else y
            d = k.down if mask & 4 else z
        elif f in (M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED):
            n, e, d = k.north + x, k.east + y, k.down + z
        elif f in (M.MAV_FRAME_BODY_OFFSET_NED, M.MAV_FRAME_BODY_FRD):
            c, s = math.cos(k.yaw), math.sin(k.yaw)
            n, e, d = k.north + c * x - s * y, k.east + s * x + c * y, k.down + z
        else:
            return
        self._apply_setpoint(n, e, d, yaw)

    def _setpoint_global(self, msg: Any) -> None:
        mask = msg.type_mask
        if mask & 0b111 == 0b111:
            return
        f = msg.coordinate_frame
        if f not in GLOBAL_FRAMES and f not in RELATIVE_ALT_FRAMES:
            return
        k = self.kin
        n, e, _ = global_to_ned(self.home, msg.lat_int / 1e7, msg.lon_int / 1e7, self.home.alt_m)
        if mask & 1 or mask & 2:
            n, e = k.north, k.east
        d = k.down if mask & 4 else (-msg.alt if f in RELATIVE_ALT_FRAMES else self.home.alt_m - msg.alt)
        self._apply_setpoint(n, e, d, None if mask & 1024 else msg.yaw)

    # ------------------------------------------------------------------ params ------
    def _param_value(self, index: int) -> None:
        spec = self.params.specs[index]
        self._emit(self._mav.param_value_encode(spec.name.encode(), self.params.wire_value(index), spec.ptype, len(self.params), index))

    # ---------------------------------------------------------------- messages ------
    def _init_messages(self) -> None:
        c = self.config
        self._commands = {
            M.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm,
            M.MAV_CMD_NAV_TAKEOFF: self._cmd_takeoff,
            M.MAV_CMD_NAV_LAND: self._cmd_land,
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH: self._cmd_rtl,
            M.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            M.MAV_CMD_DO_REPOSITION: self._cmd_reposition,
            M.MAV_CMD_MISSION_START: self._cmd_mission_start,
            M.MAV_CMD_DO_SET_MISSION_CURRENT: self._cmd_set_current,
            M.MAV_CMD_DO_PAUSE_CONTINUE: self._cmd_pause_continue,
            M.MAV_CMD_DO_CHANGE_SPEED: self._cmd_change_speed,
            M.MAV_CMD_DO_GRIPPER: self._cmd_gripper,
            M.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_capabilities,
            M.MAV_CMD_GET_HOME_POSITION: self._cmd_home,
            M.MAV_CMD_DO_SET_HOME: self._cmd_set_home,
            M.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_message_interval,
            M.MAV_CMD_INJECT_FAILURE: self._cmd_inject_failure,
        }
        home = self.home
        self._home_lat = round(home.lat_deg * 1e7)
        self._home_lon = round(home.lon_deg * 1e7)
        self._hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4 if self.px4 else M.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, M.MAV_STATE_STANDBY, 3)
        self._sys = M.MAVLink_sys_status_message(_SENSORS, _SENSORS, _SENSORS, 200, 16800, 0, 100, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        self._ess = M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_MC, M.MAV_LANDED_STATE_ON_GROUND)
        self._gps = M.MAVLink_gps_raw_int_message(0, M.GPS_FIX_TYPE_3D_FIX, 0, 0, 0, 70, 110, 0, 0, 14, 0, 400, 600, 100, 0, 0)
        self._gpi = M.MAVLink_global_position_int_message(0, 0, 0, 0, 0, 0, 0, 0, 0)
        self._lpn = M.MAVLink_local_position_ned_message(0, 0, 0, 0, 0, 0, 0)
        self._att = M.MAVLink_attitude_message(0, 0, 0, 0, 0, 0, 0)
        self._vfr = M.MAVLink_vfr_hud_message(0, 0, 0, 0, 0, 0)
        if self.config.home_at_spawn:  # as a real vehicle: home is where it booted, not the site origin
            sp = self.spawn
            g = ned_to_global(home, sp)
            hlat, hlon, halt = round(g.lat_deg * 1e7), round(g.lon_deg * 1e7), round(g.alt_m * 1000)
            local = (float(sp.north_m), float(sp.east_m), float(sp.down_m))
        else:
            hlat, hlon, halt, local = self._home_lat, self._home_lon, round(home.alt_m * 1000), (0.0, 0.0, 0.0)
        self._homemsg = M.MAVLink_home_position_message(hlat, hlon, halt, *local, [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0)
        self._origin = M.MAVLink_gps_global_origin_message(self._home_lat, self._home_lon, round(home.alt_m * 1000), 0)
        self._bat = M.MAVLink_battery_status_message(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767,
                                                     [4200, 4200, 4200, 4200] + [65535] * 6, 0, 0, -1, 100, 0,
                                                     M.MAV_BATTERY_CHARGE_STATE_OK, [0, 0, 0, 0], 0, 0)
        self._mcur = M.MAVLink_mission_current_message(0, 0, M.MISSION_STATE_NO_MISSION, 0)
        caps = (M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
                | (M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE if self.px4 else M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST))
        version = (1 << 24 | 15 << 16 | 0 << 8 | 255) if self.px4 else (4 << 24 | 5 << 16 | 7 << 8 | 255)
        self._apv = M.MAVLink_autopilot_version_message(caps, version, version, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                                        0x4D4B, 0x0001, 0x4D4F434B0000 + c.system_id, [0] * 18)
        self._builders = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self._build_heartbeat,
            M.MAVLINK_MSG_ID_SYS_STATUS: self._build_sys_status,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._build_ext_sys_state,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self._build_gps,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._build_gpi,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._build_lpn,
            M.MAVLINK_MSG_ID_ATTITUDE: self._build_attitude,
            M.MAVLINK_MSG_ID_VFR_HUD: self._build_vfr,
            M.MAVLINK_MSG_ID_HOME_POSITION: self._build_home,
            M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: self._build_origin,
            M.MAVLINK_MSG_ID_BATTERY_STATUS: self._build_battery,
            M.MAVLINK_MSG_ID_MISSION_CURRENT: self._build_mission_current,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._build_autopilot_version,
            M.MAVLINK_MSG_ID_TUNNEL: self._build_site_state,
            M.MAVLINK_MSG_ID_NAMED_VALUE_INT: self._build_grasp,
        }

    def _init_streams(self, now_s: float) -> None:
        c = self.config
        overrides = dict(c.stream_rates_hz or {})
        self._streams: list[_Stream] = []
        for i, (msg_id, (rate, cap)) in enumerate(DEFAULT_STREAMS.items()):
            rate = overrides.get(msg_id, rate)
            cap_interval = c.speedup / min(cap, c.max_wall_rate_hz)
            interval = math.inf if rate <= 0 else 1.0 / rate
            s = _Stream(msg_id, interval, cap_interval, now_s, self._builders[msg_id])
            # stagger first emissions so that a fleet does not send in bursts
            if math.isfinite(s.interval):
                s.due = now_s + ((self.system_id * 0.137 + i * 0.071) % 1.0) * min(s.interval, 1.0) * 0.5
            else:
                s.due = math.inf
            self._streams.append(s)

    def _time_boot_ms(self) -> int:
        return int((self._t - self._t0) * 1000.0) & 0xFFFFFFFF

    def _statustext(self, severity: int, text: str) -> None:
        self._emit(self._mav.statustext_encode(severity, text[:50].encode()))

    def _build_heartbeat(self) -> None:
        hb = self._hb
        b = self.mode.behavior
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        if b is not Behavior.HOLD:
            base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if b in (Behavior.MISSION, Behavior.TAKEOFF, Behavior.LAND, Behavior.RTL):
            base |= M.MAV_MODE_FLAG_AUTO_ENABLED
        if self.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        hb.base_mode = base
        hb.custom_mode = self.mode.custom_mode
        hb.system_status = M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY
        self._emit(hb)

    def _battery_pct(self) -> float:
        return max(0.0, 100.0 - 100.0 * self._flight_time_s / self.config.battery_endurance_s)

    def _build_sys_status(self) -> None:
        s = self._sys
        s.onboard_control_sensors_health = _SENSORS if self._prearm_ok() else _SENSORS & ~M.MAV_SYS_STATUS_PREARM_CHECK
        pct = self._battery_pct()
        s.voltage_battery = int(14000 + 28 * pct)
        s.current_battery = 1500 if self.armed else 50
        s.battery_remaining = int(pct)
        self._emit(s)

    def _build_ext_sys_state(self) -> None:
        self._ess.landed_state = self.landed_state
        self._emit(self._ess)

    def _global(self) -> tuple[int, int, int]:
        k = self.kin
        g = ned_to_global(self.home, (k.north, k.east, k.down))
        return round(g.lat_deg * 1e7), round(g.lon_deg * 1e7), round(g.alt_m * 1000.0)

    def _build_gps(self) -> None:
        m = self._gps
        k = self.kin
        m.time_usec = int((self._t - self._t0) * 1e6)
        m.lat, m.lon, m.alt = self._global()
        m.vel = int(math.hypot(k.vn, k.ve) * 100)
        m.cog = int(math.degrees(math.atan2(k.ve, k.vn)) % 360 * 100) if m.vel else 0
        self._emit(m)

    def _build_gpi(self) -> None:
        m = self._gpi
        k = self.kin
        m.time_boot_ms = self._time_boot_ms()
        m.lat, m.lon, m.alt = self._global()
        m.relative_alt = int(round(-k.down * 1000.0))
        m.vx, m.vy, m.vz = int(k.vn * 100), int(k.ve * 100), int(k.vd * 100)
        m.hdg = int(math.degrees(k.yaw) % 360.0 * 100) % 36000
        self._emit(m)

    def _build_lpn(self) -> None:
        m = self._lpn
        k = self.kin
        m.time_boot_ms = self._time_boot_ms()
        m.x, m.y, m.z, m.vx, m.vy, m.vz = k.north, k.east, k.down, k.vn, k.ve, k.vd
        self._emit(m)

    def _build_attitude(self) -> None:
        m = self._att
        k = self.kin
        m.time_boot_ms = self._time_boot_ms()
        m.roll, m.pitch = k.attitude()
        m.yaw = k.yaw
        self._emit(m)

    def _build_vfr(self) -> None:
        m = self._vfr
        k = self.kin
        gs = math.hypot(k.vn, k.ve)
        m.airspeed = m.groundspeed = gs
        m.heading = int(math.degrees(k.yaw) % 360.0)
        m.throttle = 50 if self.armed else 0
        m.alt = self.home.alt_m - k.down
        m.climb = -k.vd
        self._emit(m)

    def _build_home(self) -> None:
        self._homemsg.time_usec = int((self._t - self._t0) * 1e6)
        self._emit(self._homemsg)

    def _build_origin(self) -> None:
        self._emit(self._origin)

    def _build_battery(self) -> None:
        m = self._bat
        pct = self._battery_pct()
        cell = int(3500 + 7 * pct)
        m.voltages = [cell] * 4 + [65535] * 6
        m.current_battery = 1500 if self.armed else 50
        m.current_consumed = int(5000 * (100.0 - pct) / 100.0)
        m.battery_remaining = int(pct)
        m.time_remaining = int(self.config.battery_endurance_s * pct / 100.0)
        self._emit(m)

    def _build_mission_current(self) -> None:
        m = self._mcur
        n = len(self.mission.items)
        m.seq = min(self.mission_current, max(0, n - 1))
        m.total = n
        m.mission_state = self.mission_state
        m.mission_mode = 1 if self.mode.behavior is Behavior.MISSION else 0
        self._emit(m)

    def _build_autopilot_version(self) -> None:
        self._emit(self._apv)

    def _build_site_state(self) -> None:
        site = self.site
        version, payloads = self._site_cache
        if version != site.version:
            payloads = [(len(p), pad_payload(p)) for p in encode_site_state_from_flags(site.placed_flags())]
            self._site_cache = (site.version, payloads)
        mav = self._mav
        for length, padded in payloads:
            self._emit(mav.tunnel_encode(0, 0, SITE_STATE_PAYLOAD_TYPE, length, padded))


_INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1), "uint8_t": (0, 2**8 - 1), "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1), "int32_t": (-(2**31), 2**31 - 1), "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1), "uint64_t": (0, 2**64 - 1),
}
_FLOAT_MAX = 3.4028234663852886e38


_ANSWER_AGAIN = frozenset({M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_GET_HOME_POSITION,
                           M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES})
"""Requests executed again on every resend: they change nothing, and what they ask for may
have been lost with the ACK."""


def _same_params(a: tuple, b: tuple) -> bool:
    """Two parameter tuples are one command's (NaN equals NaN: "not used" in both)."""
    return all(x == y or (x != x and y != y) for x, y in zip(a, b))


def _clamp_value(ftype: str, v: Any) -> Any:
    rng = _INT_RANGES.get(ftype)
    if rng is not None:
        try:
            f = float(v)
        except (TypeError, ValueError):
            return 0
        if not math.isfinite(f):
            return rng[1] if f > 0 else (rng[0] if f < 0 else 0)
        return max(rng[0], min(rng[1], int(f)))
    if ftype in ("float", "double"):
        try:
            f = float(v)
        except (TypeError, ValueError):
            return math.nan
        if ftype == "float" and math.isfinite(f):
            return max(-_FLOAT_MAX, min(_FLOAT_MAX, f))
        return f
    return v


def _clamp_fields(msg: Any) -> None:
    """Clamp every numeric field of pymavlink message ``msg`` to its wire type's range."""
    for name, ftype in zip(msg.fieldnames, msg.fieldtypes):  # (array_lengths is in wire order)
        v = getattr(msg, name)
        if ftype == "char":
            continue
        if isinstance(v, (list, tuple)):
            setattr(msg, name, [_clamp_value(ftype, x) for x in v])
        else:
            setattr(msg, name, _clamp_value(ftype, v))


def _param_name(raw: Any) -> str:
    if isinstance(raw, (bytes, bytearray)):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]

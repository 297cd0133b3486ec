"""A foreign autopilot: simulated multicopters built on MAVSDK's server plugins.

skymason's adapters (``vehicles/mavlink.py``, ``vehicles/mavsdk_vehicle.py``) were written
against skymason's own mock autopilot, which shares their assumptions. This module is a
second autopilot that is *not ours*: every protocol rule that a MAVSDK server plugin
implements is MAVSDK's (its COMMAND_ACKs, its flight-mode and arming rules, its parameter and
mission protocols); this file only adds the physics and the commands no plugin handles.
Nothing here imports or copies ``mock_autopilot``.

What handles what (see ``tests/autopilots/README.md`` for the observed behaviour):

``ActionServer``
    COMPONENT_ARM_DISARM (COMMAND_LONG), NAV_TAKEOFF (COMMAND_LONG), DO_SET_MODE
    (COMMAND_LONG) and SET_MODE, with MAVSDK's own rules; the harness only sets the inputs
    MAVSDK offers (``set_armable``: not armable for ``prearm_s`` after boot nor in the air,
    force-arm allowed like PX4; ``set_disarmable``: not in the air unless forced;
    ``set_allow_takeoff``: only on the ground; ``set_allowable_flight_modes``), and moves the
    vehicle when a request was accepted. It also sends AUTOPILOT_VERSION at 1 Hz.
``TelemetryServer``
    GLOBAL_POSITION_INT and LOCAL_POSITION_NED (every tick, >= ``telemetry_hz`` sim Hz as far
    as ``max_wall_hz`` allows), HOME_POSITION, BATTERY_STATUS, SYS_STATUS,
    EXTENDED_SYS_STATE, GPS_RAW_INT (1 Hz sim); it answers SET_MESSAGE_INTERVAL (ACCEPTED,
    rates unchanged) and REQUEST_MESSAGE(HOME_POSITION). MAVSDK 4.1 packs the HOME_POSITION
    altitude in the wrong unit (0 mm for a 488 m home): the harness compensates unless
    ``mavsdk_home_altitude_bug=True``.
``ParamServer``
    the parameter protocol, for :data:`DEFAULT_PARAMS` (MIS_TAKEOFF_ALT = 2.5 m, ...); a
    PARAM_SET changes the simulation at once.
``MissionRawServer``
    the mission upload/download/clear protocol; in Mission mode the harness flies the
    NAV_WAYPOINT / NAV_TAKEOFF / NAV_LAND / NAV_RETURN_TO_LAUNCH items and reports
    progress with ``set_current_item_complete``.
``MavlinkDirectServer`` (raw)
    DO_REPOSITION, DO_GRIPPER, NAV_RETURN_TO_LAUNCH, NAV_LAND and MISSION_START
    (``subscribe_command``: the harness sends the COMMAND_ACK, PX4's way); any other command
    addressed to the vehicle that MAVSDK does not answer gets MAV_RESULT_UNSUPPORTED; the
    brick sensor NAMED_VALUE_INT "GRASP". TUNNEL (skymason's private site protocol) is not
    implemented: it is ignored, as a third-party autopilot would.

Transport: a MAVSDK ``raw://`` connection fed by a UDP socket bound to ``127.0.0.1`` (a free
port) that sends to the ground station's port, like PX4 SITL instance k sending to 14540+k-1.
The ground station listens: pymavlink ``udpin:127.0.0.1:PORT``, MAVSDK
``udpin://127.0.0.1:PORT`` (:attr:`ServerFleet.pymavlink_urls` / :attr:`ServerFleet.mavsdk_urls`).

>>> with ServerFleet(2, speedup=10, fail_prob=0.2, seed=1) as fleet:   # doctest: +SKIP
...     fleet.pymavlink_urls          # ['udpin:127.0.0.1:PORT1', 'udpin:127.0.0.1:PORT2']
...     fleet[1].snapshot().armed     # UAV 1 = MAVLink system 1

Time: the simulation runs ``speedup`` sim seconds per wall second; MAVSDK's own timers
(heartbeat 1 Hz, AUTOPILOT_VERSION 1 Hz, its timeouts) stay in wall time.
"""

from __future__ import annotations

import ctypes
import json
import math
import random
import socket
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.cmavsdk_loader import _cmavsdk_lib
from mavsdk.exceptions import MavsdkError
from mavsdk.plugins.action_server import ActionServer, ActionServerResult, AllowableFlightModes, FlightMode
from mavsdk.plugins.mavlink_direct_server import MavlinkDirectServer, MavlinkMessage
from mavsdk.plugins.mission_raw_server import MissionRawServer, MissionRawServerResult
from mavsdk.plugins.param_server import ParamServer
from mavsdk.plugins import telemetry_server as tsrv

from skymason.mock_autopilot.udp import free_udp_ports  # where to listen only: none of the autopilot behaviour is the mock's

__all__ = [
    "ServerAutopilot",
    "ServerFleet",
    "Home",
    "Snapshot",
    "Event",
    "DEFAULT_HOME",
    "DEFAULT_PARAMS",
    "homes_in_a_row",
    "ned_to_lla",
    "lla_to_ned",
    "free_udp_ports",
    "GRASP_NAME",
]

# -- MAVLink numbers (common.xml), local so the harness needs no pymavlink -----------------------
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4
MAV_RESULT_IN_PROGRESS = 5
MAV_RESULT_CANCELLED = 6

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_DO_REPOSITION = 192
MAV_CMD_DO_GRIPPER = 211
MAV_CMD_MISSION_START = 300
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520

MAV_FRAME_GLOBAL = 0
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_DO_REPOSITION_FLAGS_CHANGE_MODE = 1
GRIPPER_ACTION_RELEASE = 0
GRIPPER_ACTION_GRAB = 1
MAV_TYPE_QUADROTOR = 2

# Commands MAVSDK's plugins answer themselves (read from MAVSDK's sources and checked by
# tests/test_foreign_autopilot.py): the harness must not answer them a second time.
MAVSDK_ANSWERS_LONG = frozenset({
    MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_NAV_TAKEOFF, MAV_CMD_DO_SET_MODE,  # ActionServer
    MAV_CMD_SET_MESSAGE_INTERVAL, MAV_CMD_REQUEST_MESSAGE,  # TelemetryServer / core
    MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,  # core server component
})
MAVSDK_ANSWERS_INT = frozenset({MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES})
RAW_COMMANDS = (MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV_CMD_NAV_LAND, MAV_CMD_DO_REPOSITION, MAV_CMD_DO_GRIPPER,
                MAV_CMD_MISSION_START)

GRIPPER_ACKS = ("immediate", "px4", "ardupilot")
"""How :class:`ServerAutopilot` answers DO_GRIPPER (its ``gripper_ack``; see :meth:`ServerAutopilot._gripper`)."""

GRASP_NAME = "GRASP"
"""NAMED_VALUE_INT name of the brick sensor: value 1 = a brick is held, 0 = not."""

EARTH_RADIUS_M = 6371000.0

DEFAULT_PARAMS: dict[str, float] = {
    "MIS_TAKEOFF_ALT": 2.5,  # m above home: minimum (and default) take-off altitude, as PX4
    "MPC_XY_CRUISE": 3.0,  # m/s horizontal cruise (DO_REPOSITION ground speed -1 = this)
    "MPC_Z_VEL_MAX_UP": 1.0,  # m/s climb
    "MPC_Z_VEL_MAX_DN": 1.0,  # m/s descent
    "MPC_LAND_SPEED": 0.7,  # m/s descent in Land / the end of RTL
    "NAV_ACC_RAD": 2.0,  # m, published for clients; the harness snaps to targets
    "RTL_RETURN_ALT": 5.0,  # m above home (PX4 default: 60)
    "COM_DISARM_LAND": 2.0,  # s on the ground after a landing before the auto-disarm
    "COM_DISARM_PRFLT": 10.0,  # s armed on the ground without a take-off before the auto-disarm
}


# -- geodesy: PX4's azimuthal-equidistant map projection, written out here --------------------------
class Home(NamedTuple):
    """A home: latitude, longitude (degrees), altitude (metres AMSL)."""

    lat_deg: float
    lon_deg: float
    alt_m: float


DEFAULT_HOME = Home(47.397742, 8.545594, 488.0)
"""PX4 SITL's default home (Zurich)."""


def ned_to_lla(home: Sequence[float], north: float, east: float, down: float) -> tuple[float, float, float]:
    """``(lat_deg, lon_deg, alt_m)`` of the local NED point around ``home``.

    >>> lat, lon, alt = ned_to_lla(DEFAULT_HOME, 10.0, -5.0, -2.0)
    >>> [round(v, 6) for v in lla_to_ned(DEFAULT_HOME, lat, lon, alt)]
    [10.0, -5.0, -2.0]
    """
    lat0, lon0, alt0 = math.radians(home[0]), math.radians(home[1]), home[2]
    x, y = north / EARTH_RADIUS_M, east / EARTH_RADIUS_M
    c = math.hypot(x, y)
    if c < 1e-15:
        return home[0], home[1], alt0 - down
    sin_c, cos_c = math.sin(c), math.cos(c)
    lat = math.asin(cos_c * math.sin(lat0) + x * sin_c * math.cos(lat0) / c)
    lon = lon0 + math.atan2(y * sin_c, c * math.cos(lat0) * cos_c - x * math.sin(lat0) * sin_c)
    return math.degrees(lat), math.degrees(lon), alt0 - down


def lla_to_ned(home: Sequence[float], lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
    """Local NED metres of a geodetic position around ``home`` (inverse of :func:`ned_to_lla`)."""
    lat0, lon0 = math.radians(home[0]), math.radians(home[1])
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    cos_dlon = math.cos(lon - lon0)
    arg = max(-1.0, min(1.0, math.sin(lat0) * math.sin(lat) + math.cos(lat0) * math.cos(lat) * cos_dlon))
    c = math.acos(arg)
    k = c / math.sin(c) if abs(c) > 1e-15 else 1.0
    north = k * (math.cos(lat0) * math.sin(lat) - math.sin(lat0) * math.cos(lat) * cos_dlon) * EARTH_RADIUS_M
    east = k * math.cos(lat) * math.sin(lon - lon0) * EARTH_RADIUS_M
    return north, east, home[2] - alt_m


def homes_in_a_row(n: int, first: Sequence[float] = DEFAULT_HOME, spacing_m: float = 5.0) -> list[Home]:
    """``n`` homes on a line eastwards from ``first``, ``spacing_m`` apart, same altitude.

    >>> [round(lla_to_ned(DEFAULT_HOME, *h)[1], 3) for h in homes_in_a_row(3)]
    [0.0, 5.0, 10.0]
    """
    return [Home(*ned_to_lla(first, 0.0, spacing_m * i, 0.0)) for i in range(n)]


# -- records ------------------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class Event:
    """Something the autopilot did or was asked, at sim time ``t_s``.

    Kinds: ``"command"`` (a command answered by the harness: command, message, result),
    ``"mavsdk"`` (a command left to MAVSDK), ``"arm"`` / ``"mode"`` / ``"takeoff"`` (an
    ActionServer callback: its result), ``"grab"`` / ``"release"`` (gripper), ``"phase"``
    (flight phase changes), ``"param"`` (a PARAM_SET), ``"mission"`` (an upload).
    """

    t_s: float
    kind: str
    detail: dict


@dataclass(frozen=True, slots=True)
class Snapshot:
    """The simulated vehicle at sim time ``t_s`` (local NED metres around its home)."""

    t_s: float
    north_m: float
    east_m: float
    down_m: float
    lat_deg: float
    lon_deg: float
    alt_m: float
    armed: bool
    landed: bool
    mode: str
    phase: str
    holding: bool
    gripper_closed: bool
    battery_pct: float


class SimTime:
    """``speedup`` sim seconds per wall second from construction (shared by a fleet)."""

    def __init__(self, speedup: float = 1.0) -> None:
        if not (math.isfinite(speedup) and speedup > 0):
            raise ValueError(f"speedup must be a positive number, got {speedup!r}")
        self.speedup = float(speedup)
        self.t0 = time.monotonic()

    def now(self) -> float:
        return (time.monotonic() - self.t0) * self.speedup

    def wall_ms(self) -> int:
        return int((time.monotonic() - self.t0) * 1000.0)


def _num(v: Any) -> float:
    """A JSON number of MavlinkDirect (NaN arrives as ``null``)."""
    return float("nan") if v is None else float(v)


# -- one vehicle ---------------------------------------------------------------------------------
class ServerAutopilot:
    """One simulated multicopter: MAVLink system ``system_id``, component 1 (autopilot).

    It sends to ``host:gcs_port`` from a socket bound to ``host`` on a free port
    (:attr:`address`). ``home`` is its home and the origin of its local frame; it boots on
    the ground there, disarmed, in Hold. ``fail_prob`` is the probability that a grab with
    the gripper within ``grab_range_m`` of ``stock_height_m`` (metres above home) does not
    get a brick (``seed`` and the system id seed the draw). ``prearm_s``: sim seconds after
    boot during which arming is refused (pre-arm checks not passed yet). ``params``
    overrides :data:`DEFAULT_PARAMS`. ``mavsdk_home_altitude_bug``: send HOME_POSITION as
    MAVSDK 4.1's TelemetryServer packs it (altitude 0 mm for any home below 500 km); by default
    the harness compensates so the altitude is right (see :meth:`_home_position`).
    """

    def __init__(
        self,
        system_id: int,
        gcs_port: int,
        *,
        home: Sequence[float] = DEFAULT_HOME,
        host: str = "127.0.0.1",
        speedup: float = 1.0,
        clock: SimTime | None = None,
        fail_prob: float = 0.0,
        seed: int = 0,
        prearm_s: float = 2.0,
        stock_height_m: float = 0.0,
        grab_range_m: float = 0.5,
        battery_drain_pct_s: float = 0.02,
        params: dict[str, float] | None = None,
        telemetry_hz: float = 10.0,
        max_wall_hz: float = 200.0,
        mavsdk_home_altitude_bug: bool = False,
        gripper_ack: str = "immediate",
    ) -> None:
        if not 1 <= system_id <= 250:
            raise ValueError(f"system id 1..250, got {system_id}")
        if not 0.0 <= fail_prob <= 1.0:
            raise ValueError(f"fail_prob in [0, 1], got {fail_prob}")
        if gripper_ack not in GRIPPER_ACKS:
            raise ValueError(f"gripper_ack must be one of {', '.join(GRIPPER_ACKS)}, got {gripper_ack!r}")
        self.system_id = system_id
        self.host = host
        self.gcs_address = (host, int(gcs_port))
        self.home = Home(*home)
        self.clock = clock or SimTime(speedup)
        self.fail_prob = float(fail_prob)
        self.prearm_s = float(prearm_s)
        self.stock_height_m = float(stock_height_m)
        self.grab_range_m = float(grab_range_m)
        self.battery_drain_pct_s = float(battery_drain_pct_s)
        self.gripper_ack = gripper_ack
        self.params = dict(DEFAULT_PARAMS)
        if gripper_ack == "px4":  # payload_deliverer's parameters (module.yaml): enabled, 3 s timeout
            self.params.update({"PD_GRIPPER_EN": 1.0, "PD_GRIPPER_TO": 3.0})
        elif gripper_ack == "ardupilot":  # AP_Gripper: GRIP_ENABLE (the SITL gripper.parm sets 1)
            self.params.update({"GRIP_ENABLE": 1.0})
        self.params.update(params or {})
        self.telemetry_hz = float(telemetry_hz)
        self.max_wall_hz = float(max_wall_hz)
        self.mavsdk_home_altitude_bug = bool(mavsdk_home_altitude_bug)
        self._rng = random.Random(seed * 1009 + system_id)

        self._lock = threading.RLock()
        self._calls_lock = threading.Lock()
        self._calls: list[Callable[[], Any]] = []
        self._events: list[Event] = []
        # vehicle state (under _lock)
        self._pos = [0.0, 0.0, 0.0]
        self._vel = [0.0, 0.0, 0.0]
        self._yaw_deg = 0.0
        self._target: tuple[float, float, float] | None = None
        self._h_speed = self.params["MPC_XY_CRUISE"]
        self._phase = "ground"  # ground, takeoff, hold, goto, land, rtl_climb, rtl_return, mission
        self._armed = False
        self._landed = True
        self._mode = FlightMode.HOLD
        self._armed_at = 0.0
        self._landed_at: float | None = None
        self._flew_since_arm = False
        self._takeoff_alt_rel: float | None = None  # requested by the last NAV_TAKEOFF (m above home)
        self._holding = False
        # PX4 closes the gripper at boot (PayloadDeliverer::configure_gripper sends itself a GRAB)
        self._gripper_closed = gripper_ack == "px4"
        self._grip_action: int | None = None  # px4: the DO_GRIPPER action in progress
        self._grip_done_at = math.inf  # px4: sim time its PD_GRIPPER_TO runs out
        self._grip_to: tuple[int, int] = (0, 0)  # px4: who to send its final ACK to (system, component)
        self.gripper_acks: list[tuple[float, int, int]] = []
        """Every DO_GRIPPER COMMAND_ACK sent: ``(sim time, action, MAV_RESULT)``."""
        self._battery = 100.0
        self._mission: list[Any] = []
        self._mission_seq = 0
        self._mission_landing = False
        self._own_seqs: set[int] = set()
        # what MAVSDK was last told
        self._told: dict[str, Any] = {}
        self.releases: list[tuple[float, float, float, bool]] = []
        """Where the gripper opened: ``(north, east, down, a brick was held)``, local NED."""

        self._sock: socket.socket | None = None
        self._mavsdk: Mavsdk | None = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._due: dict[str, float] = {}

    # -- addresses -------------------------------------------------------------------------------
    @property
    def address(self) -> tuple[str, int]:
        """``(host, port)`` the vehicle's socket is bound to."""
        assert self._sock is not None, "not started"
        return self._sock.getsockname()

    @property
    def pymavlink_url(self) -> str:
        return f"udpin:{self.gcs_address[0]}:{self.gcs_address[1]}"

    @property
    def mavsdk_url(self) -> str:
        return f"udpin://{self.gcs_address[0]}:{self.gcs_address[1]}"

    # -- life cycle ------------------------------------------------------------------------------
    def start(self) -> ServerAutopilot:
        if self._mavsdk is not None:
            return self
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind((self.host, 0))
        sock.settimeout(0.05)
        self._sock = sock
        cfg = Configuration.create_with_component_type(ComponentType.AUTOPILOT)
        cfg.system_id = self.system_id
        _set_mav_type(cfg, MAV_TYPE_QUADROTOR)
        m = self._mavsdk = Mavsdk(cfg)
        try:
            m.add_any_connection("raw://")
            m.subscribe_raw_bytes_to_be_sent(self._send_bytes)
            sc = m.server_component()
            self._action = ActionServer(sc)
            self._telemetry = tsrv.TelemetryServer(sc)
            self._param = ParamServer(sc)
            self._mission_server = MissionRawServer(sc)
            self._direct = MavlinkDirectServer(sc)
            self._configure()
        except BaseException:
            m.destroy()
            self._mavsdk = None
            sock.close()
            raise
        for name, target in (("rx", self._rx_loop), ("sim", self._sim_loop)):
            t = threading.Thread(target=target, name=f"server-autopilot-{self.system_id}-{name}", daemon=True)
            t.start()
            self._threads.append(t)
        return self

    def _configure(self) -> None:
        a = self._action
        for name, value in self.params.items():
            self._param.provide_param_float(name, float(value))
        self._param.provide_param_int("MAV_SYS_ID", self.system_id)
        self._param.subscribe_changed_param_float(self._on_param)
        # what a PX4 multicopter with a GPS fix would allow; MAVSDK applies its own rules on top
        a.set_allowable_flight_modes(AllowableFlightModes(
            can_auto_mode=True, can_guided_mode=False, can_stabilize_mode=True, can_auto_rtl_mode=True,
            can_auto_takeoff_mode=True, can_auto_land_mode=True, can_auto_loiter_mode=True))
        self._tell("armable", (False, True))  # pre-arm checks pending; force-arm (21196) allowed
        self._tell("disarmable", (True, True))
        self._tell("allow_takeoff", True)
        self._tell("mode", FlightMode.HOLD)
        a.subscribe_arm_disarm(self._on_arm_disarm)
        a.subscribe_flight_mode_change(self._on_flight_mode)
        a.subscribe_takeoff(self._on_takeoff_cb)
        self._mission_server.subscribe_incoming_mission(self._on_incoming_mission)
        self._mission_server.subscribe_current_item_changed(self._on_current_item)
        self._mission_server.subscribe_clear_all(self._on_mission_clear)
        for cmd in RAW_COMMANDS:
            self._direct.subscribe_command(cmd, self._on_raw_command)
        self._direct.subscribe_message("COMMAND_LONG", self._on_any_command)
        self._direct.subscribe_message("COMMAND_INT", self._on_any_command)
        self._flush()

    def stop(self) -> None:
        """Stop the threads, destroy the MAVSDK instance (joins its threads), close the socket.
        Idempotent."""
        self._stop.set()
        for t in self._threads:
            t.join(timeout=5.0)
        self._threads.clear()
        m, self._mavsdk = self._mavsdk, None
        if m is not None:
            m.destroy()
        if self._sock is not None:
            self._sock.close()

    def __enter__(self) -> ServerAutopilot:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- transport -------------------------------------------------------------------------------
    def _send_bytes(self, data: bytes) -> None:  # MAVSDK's thread
        sock = self._sock
        if sock is None:
            return
        try:
            sock.sendto(data, self.gcs_address)
        except OSError:
            pass

    def _rx_loop(self) -> None:
        sock = self._sock
        assert sock is not None
        while not self._stop.is_set():
            try:
                data, _addr = sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                if self._stop.is_set():
                    return
                continue
            m = self._mavsdk
            if m is not None and data:
                m.pass_received_raw_bytes(data)

    # -- MAVSDK calls, made outside the state lock -------------------------------------------------
    def _tell(self, what: str, value: Any) -> None:
        """Queue a MAVSDK setter unless MAVSDK already has ``value`` (call under or off the lock)."""
        if self._told.get(what, object()) == value:
            return
        self._told[what] = value
        a = self._action
        if what == "armable":
            fn = lambda: a.set_armable(*value)  # noqa: E731
        elif what == "disarmable":
            fn = lambda: a.set_disarmable(*value)  # noqa: E731
        elif what == "allow_takeoff":
            fn = lambda: a.set_allow_takeoff(value)  # noqa: E731
        elif what == "mode":
            self._mode = value
            fn = lambda: a.set_flight_mode_internal(value)  # noqa: E731
        elif what == "armed":
            fn = lambda: a.set_armed_state(value)  # noqa: E731
        else:  # pragma: no cover
            raise ValueError(what)
        with self._calls_lock:
            self._calls.append(fn)

    def _flush(self) -> None:
        while True:
            with self._calls_lock:
                if not self._calls:
                    return
                fn = self._calls.pop(0)
            try:
                fn()
            except (MavsdkError, RuntimeError):
                pass

    def _event(self, event_kind: str, **detail: Any) -> None:
        with self._lock:
            self._events.append(Event(self.clock.now(), event_kind, detail))

    # -- ActionServer callbacks (MAVSDK's callback thread) ---------------------------------------------
    def _on_arm_disarm(self, result: ActionServerResult, arm: Any, _ud: Any) -> None:
        self._event("arm", arm=bool(arm.arm), force=bool(arm.force), result=result.name)
        if result != ActionServerResult.SUCCESS:
            return
        with self._lock:
            now = self.clock.now()
            self._told["armed"] = bool(arm.arm)
            if arm.arm:
                if not self._armed:
                    self._armed_at = now
                    self._flew_since_arm = False
                    self._landed_at = None
                self._armed = True
                if self._landed and self._mode == FlightMode.TAKEOFF:
                    self._start_takeoff(self._takeoff_alt_rel)
            else:
                self._armed = False
                if not self._landed:  # forced disarm in the air: it drops
                    self._pos[2] = 0.0
                    self._land_now(now, "fell")
                self._set_phase("ground")
        self._flush()

    def _on_flight_mode(self, result: ActionServerResult, mode: FlightMode, _ud: Any) -> None:
        self._event("mode", mode=FlightMode(mode).name, result=result.name)
        if result != ActionServerResult.SUCCESS:
            return
        with self._lock:
            self._mode = FlightMode(mode)
            self._told["mode"] = self._mode
            self._enter_mode(self._mode)
        self._flush()

    def _on_takeoff_cb(self, result: ActionServerResult, ok: bool, _ud: Any) -> None:
        # MAVSDK's callback carries no altitude: the take-off itself is started from the raw
        # COMMAND_LONG (see _on_any_command), under the very condition MAVSDK accepted it on.
        self._event("takeoff", result=result.name)

    def _on_param(self, p: Any, _ud: Any) -> None:
        with self._lock:
            self.params[p.name] = float(p.value)
            if p.name == "MPC_XY_CRUISE" and self._phase != "goto":
                self._h_speed = float(p.value)
        self._event("param", name=p.name, value=float(p.value))

    # -- MissionRawServer callbacks ----------------------------------------------------------------
    def _on_incoming_mission(self, result: MissionRawServerResult, plan: Any, _ud: Any) -> None:
        items = list(plan.mission_items) if result == MissionRawServerResult.SUCCESS else []
        self._event("mission", result=result.name, items=len(items))
        if result != MissionRawServerResult.SUCCESS:
            return
        with self._lock:
            self._mission = [i for i in items if getattr(i, "mission_type", 0) == 0]
            self._mission_seq = 0
            self._own_seqs.clear()

    def _on_current_item(self, item: Any, _ud: Any) -> None:
        with self._lock:
            seq = int(item.seq)
            if seq in self._own_seqs:  # the echo of a set_current_item_complete of ours
                self._own_seqs.discard(seq)
                return
            self._mission_seq = seq  # MISSION_SET_CURRENT from a ground station (or an upload)
            if self._phase == "mission":
                self._mission_target()
        self._flush()

    def _on_mission_clear(self, _type: Any, _ud: Any) -> None:
        with self._lock:
            self._mission = []
            self._mission_seq = 0

    # -- raw commands ------------------------------------------------------------------------------
    def _ack(self, msg: Any, command: int, result: int) -> None:
        self._ack_to((msg.system_id, msg.component_id), command, result)

    def _ack_to(self, to: tuple[int, int], command: int, result: int) -> None:
        fields = {"command": command, "result": result, "progress": 255, "result_param2": 0,
                  "target_system": to[0], "target_component": to[1]}
        try:
            self._direct.send_message(MavlinkMessage("COMMAND_ACK", 0, 0, to[0], to[1], json.dumps(fields)))
        except (MavsdkError, RuntimeError):
            pass

    def _addressed_to_me(self, f: dict) -> bool:
        return f.get("target_system", 0) in (0, self.system_id) and f.get("target_component", 0) in (0, 1)

    def _on_any_command(self, msg: Any, _ud: Any) -> None:
        """Every COMMAND_LONG / COMMAND_INT: notes take-off requests, answers UNSUPPORTED to the
        commands nobody here handles (MAVSDK stays silent on those)."""
        try:
            f = json.loads(msg.fields_json)
        except ValueError:
            return
        if not self._addressed_to_me(f):
            return
        cmd = int(f.get("command", -1))
        is_long = msg.message_name == "COMMAND_LONG"
        if cmd in RAW_COMMANDS:
            return  # subscribe_command has it
        if is_long and cmd == MAV_CMD_NAV_TAKEOFF:
            self._on_takeoff_request(_num(f.get("param7")))
        if cmd in (MAVSDK_ANSWERS_LONG if is_long else MAVSDK_ANSWERS_INT):
            self._event("mavsdk", command=cmd, message=msg.message_name)
            return
        self._ack(msg, cmd, MAV_RESULT_UNSUPPORTED)
        self._event("command", command=cmd, message=msg.message_name, result=MAV_RESULT_UNSUPPORTED)

    def _on_takeoff_request(self, alt_amsl: float) -> None:
        # PX4: climb to the requested AMSL altitude, but at least MIS_TAKEOFF_ALT above home
        with self._lock:
            if not self._landed:  # MAVSDK was told allow_takeoff=False: it answered UNSUPPORTED
                return
            rel = alt_amsl - self.home.alt_m if math.isfinite(alt_amsl) else None
            self._takeoff_alt_rel = rel
            self._tell("mode", FlightMode.TAKEOFF)
            if self._armed:
                self._start_takeoff(rel)
        self._flush()

    def _on_raw_command(self, msg: Any, _ud: Any) -> None:
        try:
            f = json.loads(msg.fields_json)
        except ValueError:
            return
        cmd = int(f.get("command", -1))
        p = [_num(f.get(f"param{i}")) for i in range(1, 5)]
        if msg.message_name == "COMMAND_INT":
            frame = int(f.get("frame", MAV_FRAME_GLOBAL))
            x, y, z = int(f.get("x", 0)), int(f.get("y", 0)), _num(f.get("z"))
            lat = x / 1e7 if x not in (0, 2**31 - 1) else math.nan
            lon = y / 1e7 if y not in (0, 2**31 - 1) else math.nan
        else:
            frame = MAV_FRAME_GLOBAL
            lat, lon, z = _num(f.get("param5")), _num(f.get("param6")), _num(f.get("param7"))
        if cmd == MAV_CMD_DO_GRIPPER and self.gripper_ack == "px4":
            self._px4_gripper(msg, int(round(p[1])) if math.isfinite(p[1]) else -1)
            self._flush()
            return
        with self._lock:
            if cmd == MAV_CMD_DO_REPOSITION:
                result = self._reposition(p, frame, lat, lon, z)
            elif cmd == MAV_CMD_DO_GRIPPER:
                result = self._gripper(int(round(p[1])) if math.isfinite(p[1]) else -1)
            elif cmd == MAV_CMD_NAV_RETURN_TO_LAUNCH:
                result = self._rtl()
            elif cmd == MAV_CMD_NAV_LAND:
                result = self._land_cmd(lat, lon)
            elif cmd == MAV_CMD_MISSION_START:
                result = self._mission_start()
            else:  # pragma: no cover - only subscribed commands arrive
                result = MAV_RESULT_UNSUPPORTED
        self._ack(msg, cmd, result)
        self._event("command", command=cmd, message=msg.message_name, result=result)
        if cmd == MAV_CMD_DO_GRIPPER:
            with self._lock:
                self.gripper_acks.append((self.clock.now(), int(round(p[1])) if math.isfinite(p[1]) else -1, result))
            self._send_grasp()
        self._flush()

    def _reposition(self, p: list[float], frame: int, lat: float, lon: float, alt: float) -> int:
        flags = int(p[1]) if math.isfinite(p[1]) else 0
        if not flags & MAV_DO_REPOSITION_FLAGS_CHANGE_MODE or flags & ~MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:
            return MAV_RESULT_UNSUPPORTED  # PX4's Commander: only "change mode" is supported
        if frame not in (MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_INT, MAV_FRAME_GLOBAL_RELATIVE_ALT,
                         MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            return MAV_RESULT_UNSUPPORTED
        if not self._armed or self._landed or self._phase in ("takeoff", "land"):
            return MAV_RESULT_TEMPORARILY_REJECTED  # a reposition is only flown in the air
        n, e, d = self._pos
        if math.isfinite(lat) and math.isfinite(lon):
            n, e, _ = lla_to_ned(self.home, lat, lon, self.home.alt_m)
        if math.isfinite(alt):
            d = -alt if frame in (MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) else self.home.alt_m - alt
        d = min(d, 0.0)
        if math.isfinite(p[3]):
            self._yaw_deg = math.degrees(p[3]) % 360.0
        speed = p[0] if math.isfinite(p[0]) and p[0] > 0 else self.params["MPC_XY_CRUISE"]
        self._h_speed = speed
        self._target = (n, e, d)
        self._set_phase("goto")
        self._tell("mode", FlightMode.HOLD)
        return MAV_RESULT_ACCEPTED

    def _gripper(self, action: int) -> int:
        """Move the gripper; the MAV_RESULT of its (one) ACK. No ACK senses the brick: whether
        one is held is the harness's decision, reported by GRASP. By ``gripper_ack``:

        ``"immediate"``
            ACCEPTED at once for grab (1) and release (0), DENIED for any other action.
        ``"ardupilot"``
            ArduPilot's ``GCS_MAVLINK::handle_command_do_gripper``
            (libraries/GCS_MAVLink/GCS_Common.cpp, ArduPilot master 0009b323, in the
            ``AP_GRIPPER_ENABLED`` block after ``handle_command_set_ekf_source_set``): FAILED if
            the gripper is not enabled (GRIP_ENABLE = 0), ``gripper.grab()`` / ``.release()`` and
            ACCEPTED at once, FAILED for any other action. The ACK is sent by
            ``handle_command_long`` as soon as the handler returns; a resent command (any
            ``confirmation``) is executed again.
        ``"px4"``: see :meth:`_px4_gripper` (not this method).
        """
        now = self.clock.now()
        if self.gripper_ack == "ardupilot":
            if self.params.get("GRIP_ENABLE", 1.0) < 0.5:
                return MAV_RESULT_FAILED
            if action not in (GRIPPER_ACTION_GRAB, GRIPPER_ACTION_RELEASE):
                return MAV_RESULT_FAILED
        n, e, d = self._pos
        if action == GRIPPER_ACTION_GRAB:
            near = abs(-d - self.stock_height_m) <= self.grab_range_m
            got = False
            if not self._holding and near:
                got = self._rng.random() >= self.fail_prob
                self._holding = got
            self._gripper_closed = True
            self._events.append(Event(now, "grab", {"near_stock": near, "got": got, "holding": self._holding,
                                                    "height_m": -d}))
            return MAV_RESULT_ACCEPTED
        if action == GRIPPER_ACTION_RELEASE:
            self._gripper_closed = False
            self.releases.append((n, e, d, self._holding))
            self._events.append(Event(now, "release", {"held": self._holding, "north_m": n, "east_m": e, "down_m": d}))
            self._holding = False
            return MAV_RESULT_ACCEPTED
        return MAV_RESULT_DENIED  # not a gripper action

    def _px4_gripper(self, msg: Any, action: int) -> None:
        """DO_GRIPPER as PX4's payload deliverer answers it (src/modules/payload_deliverer/
        payload_deliverer.cpp at PX4-Autopilot 000f5fdb, ``handle_vehicle_command`` and
        ``gripper_update``; gripper.cpp ``Gripper::update``):

        - gripper not valid (here PD_GRIPPER_EN = 0): FAILED (line 158);
        - an action in progress and the same action asked again (a resend): TEMPORARILY_REJECTED
          to the sender, nothing done (line 186); a different action: CANCELLED to the sender of
          the one in progress (line 173), then the new one is processed;
        - the gripper already in the asked state (grabbed, released): ACCEPTED at once, nothing
          moves (line 203; the gripper is grabbed after boot, and after a grab that closed on
          nothing);
        - else the actuator moves and IN_PROGRESS is sent (line 229); ACCEPTED follows once
          PD_GRIPPER_TO has run out (no feedback sensor: gripper.cpp ``Gripper::update``, then
          ``gripper_update`` lines 130-138), to whoever sent the command;
        - an action neither grab nor release: DENIED (line 221).
        """
        to = (msg.system_id, msg.component_id)
        replies: list[tuple[tuple[int, int], int]] = []
        with self._lock:
            now = self.clock.now()
            if self.params.get("PD_GRIPPER_EN", 1.0) < 0.5:
                replies.append((to, MAV_RESULT_FAILED))
            elif self._grip_action is not None and action == self._grip_action:
                replies.append((to, MAV_RESULT_TEMPORARILY_REJECTED))
            else:
                if self._grip_action is not None:
                    replies.append((self._grip_to, MAV_RESULT_CANCELLED))
                    self._grip_action, self._grip_done_at = None, math.inf
                if action not in (GRIPPER_ACTION_GRAB, GRIPPER_ACTION_RELEASE):
                    replies.append((to, MAV_RESULT_DENIED))
                elif self._gripper_closed == (action == GRIPPER_ACTION_GRAB):
                    replies.append((to, MAV_RESULT_ACCEPTED))
                    self._events.append(Event(now, "gripper_noop", {"action": action, "closed": self._gripper_closed}))
                else:
                    self._gripper(action)
                    self._grip_action, self._grip_to = action, to
                    self._grip_done_at = now + self.params.get("PD_GRIPPER_TO", 3.0)
                    replies.append((to, MAV_RESULT_IN_PROGRESS))
            for _to, r in replies:
                self.gripper_acks.append((now, action, r))
        for dest, r in replies:
            self._ack_to(dest, MAV_CMD_DO_GRIPPER, r)
        self._event("command", command=MAV_CMD_DO_GRIPPER, message=msg.message_name,
                    result=[r for _, r in replies])
        if replies and replies[-1][1] != MAV_RESULT_IN_PROGRESS:
            self._send_grasp()

    def _px4_gripper_done(self, now: float) -> None:
        """(Under ``_lock``, from the sim loop.) The action in progress is done once
        PD_GRIPPER_TO has run out: ACCEPTED to its sender, then a GRASP report."""
        if self._grip_action is None or now < self._grip_done_at:
            return
        action, to = self._grip_action, self._grip_to
        self._grip_action, self._grip_done_at = None, math.inf
        self.gripper_acks.append((now, action, MAV_RESULT_ACCEPTED))
        with self._calls_lock:
            self._calls.append(lambda: self._ack_to(to, MAV_CMD_DO_GRIPPER, MAV_RESULT_ACCEPTED))
            self._calls.append(self._send_grasp)

    def _rtl(self) -> int:
        self._tell("mode", FlightMode.RETURN_TO_LAUNCH)
        if not self._landed:
            self._start_rtl()
        return MAV_RESULT_ACCEPTED

    def _land_cmd(self, lat: float, lon: float) -> int:
        self._tell("mode", FlightMode.LAND)
        if not self._landed:
            n, e, _ = self._pos
            if math.isfinite(lat) and math.isfinite(lon):
                n, e, _ = lla_to_ned(self.home, lat, lon, self.home.alt_m)
            self._start_land(n, e)
        return MAV_RESULT_ACCEPTED

    def _mission_start(self) -> int:
        if not self._mission:
            return MAV_RESULT_DENIED
        self._tell("mode", FlightMode.MISSION)
        self._enter_mode(FlightMode.MISSION)
        return MAV_RESULT_ACCEPTED

    # -- flight phases (under _lock) ---------------------------------------------------------------------
    def _set_phase(self, phase: str) -> None:
        if phase != self._phase:
            self._phase = phase
            self._events.append(Event(self.clock.now(), "phase", {"phase": phase}))

    def _start_takeoff(self, alt_rel: float | None) -> None:
        alt = self.params["MIS_TAKEOFF_ALT"] if alt_rel is None else max(alt_rel, self.params["MIS_TAKEOFF_ALT"])
        n, e, _ = self._pos
        self._landed = False
        self._landed_at = None
        self._flew_since_arm = True
        self._target = (n, e, -alt)
        self._set_phase("takeoff")

    def _start_land(self, n: float, e: float) -> None:
        self._target = (n, e, self._pos[2])  # first over the landing point, then down
        self._h_speed = self.params["MPC_XY_CRUISE"]
        self._set_phase("land")

    def _start_rtl(self) -> None:
        climb_to = min(self._pos[2], -self.params["RTL_RETURN_ALT"])
        self._target = (self._pos[0], self._pos[1], climb_to)
        self._h_speed = self.params["MPC_XY_CRUISE"]
        self._set_phase("rtl_climb")

    def _hover(self) -> None:
        self._target = tuple(self._pos)
        self._set_phase("hold" if not self._landed else "ground")

    def _land_now(self, now: float, why: str = "landed") -> None:
        self._pos[2] = 0.0
        self._vel = [0.0, 0.0, 0.0]
        self._landed = True
        self._landed_at = now
        self._target = None
        self._events.append(Event(now, "phase", {"phase": "ground", "why": why}))
        self._phase = "ground"

    def _enter_mode(self, mode: FlightMode) -> None:
        """React to a mode MAVSDK accepted (or the harness switched to)."""
        if mode == FlightMode.TAKEOFF:
            if self._armed and self._landed:
                self._start_takeoff(None)
            elif not self._landed:
                self._hover()
        elif mode == FlightMode.LAND:
            if not self._landed:
                self._start_land(self._pos[0], self._pos[1])
        elif mode == FlightMode.RETURN_TO_LAUNCH:
            if not self._landed:
                self._start_rtl()
        elif mode == FlightMode.MISSION:
            if self._mission and self._armed:
                self._set_phase("mission")
                self._mission_target()
        elif not self._landed:
            self._hover()

    def _mission_target(self) -> None:
        """Set the target of the current mission item; complete the items that have none."""
        while self._mission_seq < len(self._mission):
            it = self._mission[self._mission_seq]
            cmd, frame = int(it.command), int(it.frame)
            if cmd in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_LAND):
                n, e, d = self._pos
                if it.x or it.y:
                    n, e, _ = lla_to_ned(self.home, it.x / 1e7, it.y / 1e7, self.home.alt_m)
                if cmd == MAV_CMD_NAV_LAND:
                    self._start_land(n, e)
                    self._mission_landing = True
                    return
                z = float(it.z)
                d = -z if frame in (MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) else self.home.alt_m - z
                if cmd == MAV_CMD_NAV_TAKEOFF:
                    if self._landed:
                        self._start_takeoff(-d)
                        self._phase = "mission"
                    else:
                        self._target = (self._pos[0], self._pos[1], min(d, self._pos[2]))
                    return
                self._target = (n, e, min(d, 0.0))
                self._h_speed = self.params["MPC_XY_CRUISE"]
                return
            if cmd == MAV_CMD_NAV_RETURN_TO_LAUNCH:
                self._complete_item()
                self._tell("mode", FlightMode.RETURN_TO_LAUNCH)
                self._start_rtl()
                return
            self._complete_item()  # DO_ items and the like: nothing to fly
        # mission finished: PX4 holds at the last position
        self._tell("mode", FlightMode.HOLD)
        self._hover()

    def _complete_item(self) -> None:
        self._mission_seq += 1
        self._own_seqs.add(self._mission_seq)
        ms = self._mission_server
        with self._calls_lock:
            self._calls.append(ms.set_current_item_complete)

    # -- the simulation loop -------------------------------------------------------------------------
    def _sim_loop(self) -> None:
        wall_dt = 1.0 / max(1.0, min(self.max_wall_hz, max(self.telemetry_hz * self.clock.speedup, 20.0)))
        last = self.clock.now()
        while not self._stop.wait(wall_dt):
            now = self.clock.now()
            dt, last = now - last, now
            try:
                snap = self._tick(now, dt)
                self._flush()
                self._publish(snap)
            except (MavsdkError, RuntimeError):
                if self._stop.is_set():
                    return

    def _tick(self, now: float, dt: float) -> Snapshot:
        with self._lock:
            p = self.params
            if not self._landed and self._target is not None:
                self._step(dt)
            reached = self._target is not None and all(abs(a - b) < 1e-6 for a, b in zip(self._pos, self._target))
            if reached:
                self._on_reached(now)
            if self._armed:
                self._battery = max(0.0, self._battery - self.battery_drain_pct_s * dt)
            self._px4_gripper_done(now)
            # PX4's auto-disarm: after a landing, or armed on the ground without a take-off
            if self._armed and self._landed:
                if self._landed_at is not None and now - self._landed_at >= p["COM_DISARM_LAND"]:
                    self._disarm_auto(now, "landed")
                elif not self._flew_since_arm and now - self._armed_at >= p["COM_DISARM_PRFLT"]:
                    self._disarm_auto(now, "no take-off")
            # arming an armed vehicle is fine (PX4: ACCEPTED); arming in the air is not
            self._tell("armable", (now >= self.prearm_s and (self._landed or self._armed), True))
            self._tell("disarmable", (self._landed, True))
            self._tell("allow_takeoff", self._landed)
            return self._snapshot(now)

    def _disarm_auto(self, now: float, why: str) -> None:
        self._armed = False
        self._landed_at = None
        self._events.append(Event(now, "disarm", {"why": why}))
        self._tell("armed", False)

    def _step(self, dt: float) -> None:
        p = self.params
        n, e, d = self._pos
        tn, te, td = self._target  # type: ignore[misc]
        dn, de = tn - n, te - e
        dh = math.hypot(dn, de)
        hs = self._h_speed * dt
        if self._phase == "land" and dh < 1e-6:
            td = 0.0  # over the landing point: descend
        if dh <= hs:
            nn, ne = tn, te
        else:
            nn, ne = n + dn / dh * hs, e + de / dh * hs
        dd = td - d
        rate = p["MPC_Z_VEL_MAX_UP"] if dd < 0 else (p["MPC_LAND_SPEED"] if self._phase in ("land", "rtl_land") else p["MPC_Z_VEL_MAX_DN"])
        vs = rate * dt
        nd = td if abs(dd) <= vs else d + math.copysign(vs, dd)
        if self._phase in ("land", "rtl_land") and dh <= hs:
            self._target = (tn, te, 0.0)
        if dt > 0:
            self._vel = [(nn - n) / dt, (ne - e) / dt, (nd - d) / dt]
        self._pos = [nn, ne, min(nd, 0.0)]
        if nd >= -1e-6 and td >= 0.0 and self._phase not in ("takeoff", "land", "rtl_land"):
            # sent into the ground (flat, at the home altitude): it touches down and the land
            # detector takes over (auto-disarm after COM_DISARM_LAND), as PX4 would
            self._land_now(self.clock.now(), "touched the ground")

    def _on_reached(self, now: float) -> None:
        ph = self._phase
        if ph in ("land", "rtl_land"):
            if self._pos[2] >= -1e-6:
                self._land_now(now)
                if self._mission_landing:
                    self._mission_landing = False
                    self._complete_item()
            return
        if ph == "takeoff":
            self._tell("mode", FlightMode.HOLD)
            self._hover()
        elif ph == "goto":
            self._set_phase("hold")
        elif ph == "rtl_climb":
            self._target = (0.0, 0.0, self._pos[2])
            self._set_phase("rtl_return")
        elif ph == "rtl_return":
            self._target = (0.0, 0.0, 0.0)
            self._set_phase("rtl_land")
        elif ph == "mission":
            self._complete_item()
            self._mission_target()
        self._vel = [0.0, 0.0, 0.0]

    def _snapshot(self, now: float) -> Snapshot:
        n, e, d = self._pos
        lat, lon, alt = ned_to_lla(self.home, n, e, d)
        return Snapshot(now, n, e, d, lat, lon, alt, self._armed, self._landed, FlightMode(self._mode).name,
                        self._phase, self._holding, self._gripper_closed, self._battery)

    def _every(self, name: str, rate_hz_sim: float) -> bool:
        """Due now? (``rate_hz_sim`` in sim time, at most 50 Hz wall)."""
        t = time.monotonic()
        if t >= self._due.get(name, 0.0):
            self._due[name] = t + max(0.02, 1.0 / (rate_hz_sim * self.clock.speedup))
            return True
        return False

    def _publish(self, s: Snapshot) -> None:
        t = self._telemetry
        vel = tsrv.VelocityNed(*self._vel)
        _try(t.publish_position, tsrv.Position(s.lat_deg, s.lon_deg, s.alt_m, -s.down_m), vel, tsrv.Heading(self._yaw_deg))
        _try(t.publish_position_velocity_ned, tsrv.PositionVelocityNed(tsrv.PositionNed(s.north_m, s.east_m, s.down_m), vel))
        if self._every("slow", 1.0):
            _try(t.publish_home, self._home_position())
            bat = tsrv.Battery(14.0 + 2.6 * s.battery_pct / 100.0, s.battery_pct / 100.0)
            _try(t.publish_battery, bat)
            _try(t.publish_sys_status, bat, False, True, True, True, True)
            landed = (tsrv.LandedState.ON_GROUND if s.landed else
                      tsrv.LandedState.TAKING_OFF if s.phase == "takeoff" else
                      tsrv.LandedState.LANDING if s.phase in ("land", "rtl_land") else tsrv.LandedState.IN_AIR)
            _try(t.publish_extended_sys_state, tsrv.VtolState.MC, landed)
            _try(t.publish_raw_gps, tsrv.RawGps(int(s.t_s * 1e6), s.lat_deg, s.lon_deg, s.alt_m, 0.8, 1.2),
                 tsrv.GpsInfo(12, tsrv.FixType.FIX_3D))
        if self._every("grasp", 2.0):
            self._send_grasp()

    def _home_position(self) -> Any:
        """What to give ``TelemetryServer.publish_home``. MAVSDK 4.1 packs HOME_POSITION.altitude
        as ``absolute_altitude_m * 1E-3`` (it should be ``* 1E3``: millimetres), so a 488 m home
        goes out as 0 mm. Unless ``mavsdk_home_altitude_bug``, the harness hands it the altitude
        times 1E6, so that the message carries the right millimetres (float32 keeps them to
        0.1 mm), as PX4's would."""
        h = self.home
        alt = h.alt_m if self.mavsdk_home_altitude_bug else h.alt_m * 1e6
        return tsrv.Position(h.lat_deg, h.lon_deg, alt, 0.0)

    def _send_grasp(self) -> None:
        with self._lock:
            held = 1 if self._holding else 0
        fields = {"time_boot_ms": self.clock.wall_ms(), "name": GRASP_NAME, "value": held}
        try:
            self._direct.send_message(MavlinkMessage("NAMED_VALUE_INT", 0, 0, 0, 0, json.dumps(fields)))
        except (MavsdkError, RuntimeError):
            pass

    # -- inspection (tests) ---------------------------------------------------------------------------
    def snapshot(self) -> Snapshot:
        with self._lock:
            return self._snapshot(self.clock.now())

    @property
    def events(self) -> list[Event]:
        with self._lock:
            return list(self._events)

    def events_of(self, kind: str) -> list[Event]:
        return [e for e in self.events if e.kind == kind]

    @property
    def mission_items(self) -> list[Any]:
        with self._lock:
            return list(self._mission)

    def __repr__(self) -> str:
        return f"ServerAutopilot(system_id={self.system_id}, gcs={self.gcs_address}, home={tuple(self.home)})"


def _try(fn: Callable[..., Any], *args: Any) -> None:
    try:
        fn(*args)
    except MavsdkError:  # e.g. UNSUPPORTED: the message could not be queued
        pass


def _set_mav_type(cfg: Configuration, mav_type: int) -> None:
    """HEARTBEAT ``type``: ``mavsdk_configuration_set_mav_type`` is exported by libcmavsdk but not
    wrapped in Python (an autopilot configuration says MAV_TYPE_GENERIC otherwise)."""
    try:
        fn = _cmavsdk_lib.mavsdk_configuration_set_mav_type
    except AttributeError:
        return
    fn.argtypes = [ctypes.c_void_p, ctypes.c_uint8]
    fn.restype = None
    fn(cfg._handle, mav_type)


# -- a fleet ---------------------------------------------------------------------------------------------
class ServerFleet:
    """``n`` :class:`ServerAutopilot` (systems 1..n) on one sim clock; a context manager
    (``with`` or ``async with``) that starts them on free loopback ports and stops them all
    (joining every MAVSDK thread) on exit.

    ``homes``: one home per vehicle (default: :func:`homes_in_a_row` from
    :data:`DEFAULT_HOME`, ``spacing_m`` apart eastwards). Other keywords go to every
    :class:`ServerAutopilot`.
    """

    def __init__(self, n: int = 1, *, speedup: float = 1.0, fail_prob: float = 0.0, seed: int = 0,
                 homes: Sequence[Sequence[float]] | None = None, spacing_m: float = 5.0, host: str = "127.0.0.1",
                 **options: Any) -> None:
        if not 1 <= n <= 250:
            raise ValueError(f"a fleet has 1..250 vehicles, got {n}")
        homes = list(homes) if homes is not None else homes_in_a_row(n, spacing_m=spacing_m)
        if len(homes) != n:
            raise ValueError(f"{len(homes)} homes for {n} vehicles")
        self.n = n
        self.host = host
        self.clock = SimTime(speedup)
        self.speedup = self.clock.speedup
        self._homes = [Home(*h) for h in homes]
        self._kw = dict(fail_prob=fail_prob, seed=seed, **options)
        self.autopilots: list[ServerAutopilot] = []

    def start(self) -> ServerFleet:
        if self.autopilots:
            return self
        ports = free_udp_ports(self.n, self.host)
        try:
            for k in range(1, self.n + 1):
                ap = ServerAutopilot(k, ports[k - 1], home=self._homes[k - 1], host=self.host, clock=self.clock, **self._kw)
                self.autopilots.append(ap)
                ap.start()
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        for ap in self.autopilots:
            ap.stop()

    def __enter__(self) -> ServerFleet:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    async def __aenter__(self) -> ServerFleet:
        return self.start()

    async def __aexit__(self, *exc: object) -> None:
        self.close()

    def __getitem__(self, k: int) -> ServerAutopilot:
        """UAV ``k`` (1-based: the MAVLink system id)."""
        if not 1 <= k <= len(self.autopilots):
            raise IndexError(f"no UAV {k}: the fleet has UAVs 1..{len(self.autopilots)}")
        return self.autopilots[k - 1]

    def __iter__(self) -> Iterator[ServerAutopilot]:
        return iter(self.autopilots)

    def __len__(self) -> int:
        return len(self.autopilots)

    @property
    def homes(self) -> list[Home]:
        return list(self._homes)

    @property
    def pymavlink_urls(self) -> list[str]:
        """One per UAV: ``udpin:127.0.0.1:PORT`` (the ground station listens there)."""
        return [ap.pymavlink_url for ap in self.autopilots]

    @property
    def mavsdk_urls(self) -> list[str]:
        """One per UAV: ``udpin://127.0.0.1:PORT``."""
        return [ap.mavsdk_url for ap in self.autopilots]

    def now_s(self) -> float:
        return self.clock.now()

    def __repr__(self) -> str:
        return f"ServerFleet(n={self.n}, speedup={self.speedup}, urls={self.pymavlink_urls})"

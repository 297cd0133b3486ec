"""MAVSDK 4 plumbing under :class:`~skymason.vehicles.mavsdk_vehicle.MavsdkVehicle`: the shared
connection (:class:`MavsdkConnection`: one ``mavsdk_server``-less C library handle per URL,
its worker threads), MAVSDK log routing, result classification, unit conversions (local NED
<-> MAVSDK's global goto), the MAVLink numbers the backend needs and the per-call timeout.

Addresses: MAVSDK neither exposes them nor binds a system id to one. Its UDP connection sends
each packet meant for a system to every address that id has been heard from, and merges what
they all send into one ``System`` (``tests/test_link_binding.py`` shows it). On this backend a
local process sending as a vehicle's id therefore gets the mission's commands too, and its
telemetry counts as the vehicle's (``--allow-readdress`` changes nothing here). What holds:
two autopilots sending position telemetry as one id are refused at start-up by their two boot
clocks (:class:`~skymason.vehicles.startup.BootClockWatch`); a URL that carries another id
than its UAV's is said so (:meth:`MavsdkConnection.heard_ids`,
:func:`~skymason.vehicles.startup.wrong_id_message`). Where other processes can reach the
vehicles' port, fly with ``--backend mavlink``: its links bind addresses, and can sign."""

from __future__ import annotations

import asyncio
import concurrent.futures
import ctypes
import functools
import logging
from collections.abc import Callable, Sequence
from typing import Any

from skymason.vehicles.geo import GeoOrigin, global_to_ned, ned_to_global
from skymason.planner.geometry import Ned
from skymason.vehicles.base import VehicleError
from skymason.vehicles.clock import Clock

__all__ = ['log', 'SIGNING_UNSUPPORTED', 'MAV_RESULT_ACCEPTED', 'MAV_RESULT_TEMPORARILY_REJECTED', 'MAV_RESULT_DENIED', 'MAV_RESULT_UNSUPPORTED', 'MAV_RESULT_FAILED', 'MAV_RESULT_IN_PROGRESS', 'MAV_CMD_DO_SET_MODE', 'MAV_CMD_DO_GRIPPER', 'MAV_CMD_REQUEST_MESSAGE', 'MAVLINK_MSG_ID_HOME_POSITION', 'MAV_MODE_FLAG_CUSTOM_MODE_ENABLED', 'ARDUPILOT_GUIDED', 'MAV_AUTOPILOT_ARDUPILOTMEGA', 'TUNNEL_PAYLOAD_LEN', 'LOST_RESULTS', 'REJECTED_RESULTS', 'mavsdk_module', 'ned_to_goto', 'position_to_ned', 'gripper_result_to_mav_result', 'command_long_fields', 'route_mavsdk_logs', 'MavsdkConnection', 'set_mavsdk_timeout', 'default_mavsdk_timeout']


log = logging.getLogger(__name__)


SIGNING_UNSUPPORTED = ("--signing-key: the MAVSDK backend cannot sign: MAVSDK 4's Python binding has no MAVLink 2 "
                       "signing; use --backend mavlink")
"""The one-line refusal of a signing key by the MAVSDK backend."""


# MAVLink constants (common.xml), kept local: this module does not need pymavlink
MAV_RESULT_ACCEPTED = 0


MAV_RESULT_TEMPORARILY_REJECTED = 1


MAV_RESULT_DENIED = 2


MAV_RESULT_UNSUPPORTED = 3


MAV_RESULT_FAILED = 4


MAV_RESULT_IN_PROGRESS = 5


MAV_CMD_DO_SET_MODE = 176


MAV_CMD_DO_GRIPPER = 211


MAV_CMD_REQUEST_MESSAGE = 512


MAVLINK_MSG_ID_HOME_POSITION = 242


MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1


ARDUPILOT_GUIDED = 4


MAV_AUTOPILOT_ARDUPILOTMEGA = 3


TUNNEL_PAYLOAD_LEN = 128


LOST_RESULTS = frozenset({"NO_SYSTEM", "CONNECTION_ERROR", "TIMEOUT"})


REJECTED_RESULTS = frozenset({"DENIED", "FAILED", "UNSUPPORTED", "COMMAND_DENIED", "COMMAND_DENIED_LANDED_STATE_UNKNOWN",
                               "COMMAND_DENIED_NOT_LANDED"})


def mavsdk_module() -> Any:
    """The ``mavsdk`` package, imported on first use (the module imports without it)."""
    import mavsdk

    return mavsdk


# -- pure helpers (unit-tested) -----------------------------------------------------------------
def ned_to_goto(origin: GeoOrigin, target: Ned) -> tuple[float, float, float]:
    """``(lat_deg, lon_deg, alt_m AMSL)`` for ``Action.goto_location`` to the local NED ``target``."""
    g = ned_to_global(origin, target)
    return g.lat_deg, g.lon_deg, g.alt_m


def position_to_ned(origin: GeoOrigin, lat_deg: float, lon_deg: float, alt_m: float) -> Ned:
    """Local NED metres of a MAVSDK ``Position`` (degrees, metres AMSL) around ``origin``."""
    n, e, d = global_to_ned(origin, lat_deg, lon_deg, alt_m)
    return Ned(n, e, d)


def gripper_result_to_mav_result(result: Any) -> int | None:
    """The MAV_RESULT a ``mavsdk.plugins.gripper.GripperResult`` stands for, or ``None`` when no
    ACK came (NO_SYSTEM, TIMEOUT, UNKNOWN: the vehicle may be lost).

    MAVSDK reports both MAV_RESULT_FAILED and MAV_RESULT_DENIED as ``FAILED``: it is taken as
    FAILED (the conservative reading: the brick is still held). BUSY (not executed) is FAILED too.
    """
    name = getattr(result, "name", str(result))
    return {"SUCCESS": MAV_RESULT_ACCEPTED, "FAILED": MAV_RESULT_FAILED, "BUSY": MAV_RESULT_FAILED,
            "UNSUPPORTED": MAV_RESULT_UNSUPPORTED}.get(name)


def command_long_fields(target: int, command: int, params: Sequence[float], confirmation: int = 0) -> dict[str, Any]:
    """The fields of a COMMAND_LONG for ``MavlinkDirect`` (JSON-able)."""
    p = list(params) + [0.0] * (7 - len(params))
    fields: dict[str, Any] = {"target_system": target, "target_component": 1, "command": command,
                              "confirmation": confirmation}
    fields.update({f"param{i + 1}": float(v) for i, v in enumerate(p)})
    return fields


_MAVSDK_LOG_LEVELS = {0: logging.DEBUG, 1: logging.INFO, 2: logging.WARNING, 3: logging.ERROR}


_logs_routed = False


def route_mavsdk_logs(logger: logging.Logger | None = None) -> None:
    """Send MAVSDK's log lines (printed to stdout by default) to ``logger`` (``mavsdk``).

    Process-wide (MAVSDK has one log sink); idempotent.
    """
    global _logs_routed
    if _logs_routed:
        return
    target = logger or logging.getLogger("mavsdk")

    def sink(level: Any, message: str, file: str | None, line: int) -> bool:
        try:
            target.log(_MAVSDK_LOG_LEVELS.get(int(level), logging.INFO), "%s", message)
        except Exception:  # never raise into MAVSDK's thread
            pass
        return True

    mavsdk_module().log_subscribe(sink)
    _logs_routed = True


# -- the connection -----------------------------------------------------------------------------
class MavsdkConnection:
    """One ``Mavsdk`` instance on one connection URL (``udpin://HOST:PORT``, ``tcpout://...``,
    ``serial:///dev/ttyUSB0:57600``...), shared by the vehicles behind it, and the thread pool
    every blocking MAVSDK call of those vehicles runs on.

    ``timeout_s`` is MAVSDK's own command/parameter timeout in *wall* seconds (``None``: keep
    MAVSDK's default). Reference-counted: :meth:`acquire` by each vehicle, the last
    :meth:`release` closes.
    """

    def __init__(self, url: str, *, timeout_s: float | None = None, workers: int = 4, route_logs: bool = True) -> None:
        self.url = url
        self.timeout_s = timeout_s
        self._workers = workers
        self._route_logs = route_logs
        self._mavsdk: Any = None
        self._executor: concurrent.futures.ThreadPoolExecutor | None = None
        self._users = 0
        self._closed = False
        self.system_id = 245  # MAVSDK's ground-station id, read from the configuration on open

    @property
    def is_open(self) -> bool:
        return self._mavsdk is not None and not self._closed

    async def open(self) -> MavsdkConnection:
        if self._mavsdk is not None:
            return self
        if self._closed:
            raise VehicleError(0, f"connection {self.url} is closed")
        m = mavsdk_module()
        if self._route_logs:
            route_mavsdk_logs()
        self._executor = concurrent.futures.ThreadPoolExecutor(self._workers, thread_name_prefix="mavsdk")
        try:
            cfg = m.Configuration.create_with_component_type(m.ComponentType.GROUND_STATION)
            self.system_id = cfg.system_id
            self._mavsdk = m.Mavsdk(cfg)
            if self.timeout_s is not None:
                set_mavsdk_timeout(self._mavsdk, self.timeout_s)
            await self.run(self._mavsdk.add_any_connection_with_handle_and_forwarding, self.url, m.ForwardingOption.OFF)
        except Exception as exc:
            await self._teardown()
            self._closed = False
            raise VehicleError(0, f"cannot open MAVSDK connection {self.url}: {exc}") from None
        return self

    async def run(self, fn: Callable[..., Any], *args: Any) -> Any:
        """Run the blocking ``fn(*args)`` on the pool; returns its result (exceptions as raised)."""
        return await self.submit(fn, *args)

    def submit(self, fn: Callable[..., Any], *args: Any) -> asyncio.Future[Any]:
        """``fn(*args)`` on the pool, as an asyncio future whose exception is always retrieved
        (a caller that stops waiting, e.g. on a lost vehicle, leaves no warning behind)."""
        if self._executor is None or self._closed:
            raise VehicleError(0, f"connection {self.url} is not open")
        fut = asyncio.get_running_loop().run_in_executor(self._executor, functools.partial(fn, *args))
        fut.add_done_callback(lambda f: f.cancelled() or f.exception())
        return fut

    def systems(self) -> list[Any]:
        """The systems discovered so far (raw ``mavsdk.System`` objects); cheap, non-blocking."""
        return self._mavsdk.get_systems() if self.is_open else []

    def heard_ids(self) -> dict[int, None]:
        """The system ids of the autopilots discovered on this connection, as
        :meth:`MavlinkLink.heard_ids <skymason.vehicles.mavlink_link.MavlinkLink.heard_ids>`
        but without addresses (MAVSDK does not expose them: ``None`` each). Calls into MAVSDK:
        run it on the pool (:meth:`run`)."""
        ids: dict[int, None] = {}
        for s in self.systems():
            try:
                if s.has_autopilot():
                    ids[int(s.get_system_id())] = None
            except RuntimeError:  # destroyed meanwhile
                continue
        return dict(sorted(ids.items()))

    def acquire(self) -> None:
        self._users += 1

    async def release(self) -> None:
        self._users -= 1
        if self._users <= 0:
            await self.close()

    async def close(self) -> None:
        """Wait for calls in flight (bounded by MAVSDK's timeouts), then destroy the instance."""
        if self._closed:
            return
        self._closed = True
        await self._teardown()

    async def _teardown(self) -> None:
        ex, self._executor = self._executor, None
        m, self._mavsdk = self._mavsdk, None
        loop = asyncio.get_running_loop()

        def stop() -> None:
            if ex is not None:
                ex.shutdown(wait=True, cancel_futures=True)
            if m is not None:
                m.destroy()  # unsubscribes, destroys plugins and systems, joins MAVSDK's threads

        await loop.run_in_executor(None, stop)

    async def __aenter__(self) -> MavsdkConnection:
        return await self.open()

    async def __aexit__(self, *exc: object) -> None:
        await self.close()


def set_mavsdk_timeout(mavsdk_obj: Any, timeout_s: float) -> bool:
    """``Mavsdk::set_timeout_s`` through the C symbol ``mavsdk_set_timeout_s(mavsdk_t, double)``:
    the Python binding (``mavsdk/mavsdk.py``) does not wrap it. False if unavailable."""
    try:
        from mavsdk.cmavsdk_loader import _cmavsdk_lib

        fn = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_double)(("mavsdk_set_timeout_s", _cmavsdk_lib))
        fn(mavsdk_obj._handle, float(timeout_s))
        return True
    except (AttributeError, ImportError, OSError, TypeError):
        log.debug("mavsdk_set_timeout_s is not available: MAVSDK keeps its default timeouts")
        return False


def default_mavsdk_timeout(ack_timeout_s: float, clock: Clock) -> float:
    """MAVSDK's wall-clock command timeout for an adapter whose ACK timeout is ``ack_timeout_s``
    mission seconds: scaled by the clock's speed-up (so a lost ACK costs the same mission time
    as with the pymavlink adapter), clamped to 0.05..0.5 s (0.5 s is MAVSDK's default).

    >>> default_mavsdk_timeout(1.5, Clock(20))
    0.075
    >>> default_mavsdk_timeout(1.5, Clock(1))
    0.5
    """
    return min(0.5, max(0.05, ack_timeout_s / clock.speedup))

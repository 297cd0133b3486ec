"""Thin asyncio UDP driver around a sans-IO :class:`~skymason.mock_autopilot.vehicle.MockVehicle`.

Each vehicle owns one UDP socket bound to its local address and sends to the address its
link is configured for: the client port (14540 + k - 1 like PX4 SITL), and that of its
ground-station link if it has one. A datagram from any other address is still read (MAVLink
has no addresses), but never changes where the vehicle sends: a stray or hostile datagram
cannot take the vehicle's telemetry away from its ground station. A link configured without
a remote (``remote=None``: a ``udpout:`` client connects to the vehicle's port) latches onto
the first sender of a valid MAVLink packet (with signing on: of a validly signed one) and
keeps it; with signing on it moves only to another sender of validly signed packets.

Privileges: a datagram from a configured (or latched) link address is ``from_link`` for
:meth:`MockVehicle.receive_bytes` (unsigned parameter writes and, opted in, fault injection
need that).

Timing uses the event loop's clock through :class:`SimClock`: sim seconds = (wall seconds
since start) x speedup. The vehicle is ticked with ``loop.call_at`` at its own
``next_deadline()`` (no task, no busy loop; at least :data:`MIN_WALL_TICK_S` apart). An
exception in one tick is counted (:attr:`VehicleEndpoint.tick_errors`), logged once, and
never stops the timer.
"""

from __future__ import annotations

import asyncio
import logging
import math
import socket
from collections.abc import Callable
from typing import Any

from skymason.mock_autopilot.errors import ConfigError
from skymason.mock_autopilot.vehicle import MockVehicle

__all__ = ["SimClock", "VehicleEndpoint", "free_udp_ports", "MIN_WALL_TICK_S"]

MIN_WALL_TICK_S = 0.002
"""Shortest wall-clock gap between two ticks of one vehicle, seconds."""

logger = logging.getLogger(__name__)


class SimClock:
    """Sim time = (loop time - start) x ``speedup``, in seconds; shared by a fleet."""

    def __init__(self, speedup: float = 1.0, *, loop: asyncio.AbstractEventLoop | None = None):
        if not (math.isfinite(speedup) and speedup > 0):
            raise ConfigError(f"speedup must be a positive number, got {speedup!r}")
        self.speedup = float(speedup)
        self.loop = loop or asyncio.get_running_loop()
        self.t0 = self.loop.time()

    def now(self) -> float:
        """Current sim time, seconds."""
        return (self.loop.time() - self.t0) * self.speedup

    def wall_time(self, sim_s: float) -> float:
        """Loop time at which sim time reaches ``sim_s``."""
        return self.t0 + sim_s / self.speedup


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, on_datagram: Callable[[bytes, tuple[Any, ...]], None]):
        self.on_datagram = on_datagram

    def datagram_received(self, data: bytes, addr: tuple[Any, ...]) -> None:
        self.on_datagram(data, addr)

    def error_received(self, exc: Exception) -> None:  # ICMP port unreachable etc.: the client is not up yet
        pass


class VehicleEndpoint:
    """One vehicle on one UDP socket.

    ``bind`` is the local ``(host, port)`` (port 0 = any free port), ``remote`` the address it
    sends to (``None``: latch onto the first valid sender, see the module docstring).
    ``on_datagram`` replaces the default input path (the fleet uses it to make a shared-port
    fleet a bus: a datagram reaching any vehicle socket is fed to every vehicle).
    ``gcs`` = ``(bind, remote)`` opens a second, ground-station link on its own socket, as PX4
    SITL gives every instance (UDP 18570 + k to 14550): everything the vehicle sends goes out
    on both links, commands come in on both, and the links' remotes stay as configured, so a
    ground station on the second link watches without taking the first over.
    """

    def __init__(self, vehicle: MockVehicle, clock: SimClock, *, bind: tuple[str, int], remote: tuple[str, int] | None,
                 on_datagram: Callable[[VehicleEndpoint, bytes, tuple[Any, ...]], None] | None = None,
                 gcs: tuple[tuple[str, int], tuple[str, int]] | None = None):
        self.vehicle = vehicle
        self.clock = clock
        self.bind = bind
        self.remote = remote
        self.default_remote = remote
        self.latched = False  # remote=None: a sender has been latched onto
        self.foreign_datagrams = 0  # datagrams from addresses that are not a link's remote
        self.tick_errors = 0
        self._on_datagram = on_datagram
        self.transport: asyncio.DatagramTransport | None = None
        self._timer: asyncio.TimerHandle | None = None
        self._timer_when = math.inf
        self.datagrams_in = 0
        self.datagrams_out = 0
        self.gcs_bind: tuple[str, int] | None
        self.gcs_remote: tuple[str, int] | None
        self.gcs_bind, self.gcs_remote = gcs if gcs is not None else (None, None)
        self.gcs_transport: asyncio.DatagramTransport | None = None

    async def start(self) -> None:
        loop = self.clock.loop
        try:
            transport, _ = await loop.create_datagram_endpoint(lambda: _Protocol(self._received), local_addr=self.bind)
        except OSError as exc:
            raise ConfigError(f"UAV {self.vehicle.system_id}: cannot bind UDP {self.bind[0]}:{self.bind[1]}: {exc.strerror or exc}") from None
        self.transport = transport
        if self.gcs_bind is not None:
            try:
                gt, _ = await loop.create_datagram_endpoint(lambda: _Protocol(self._received_gcs), local_addr=self.gcs_bind)
            except OSError as exc:
                raise ConfigError(f"UAV {self.vehicle.system_id}: cannot bind the ground-station UDP "
                                  f"{self.gcs_bind[0]}:{self.gcs_bind[1]}: {exc.strerror or exc}") from None
            self.gcs_transport = gt
        self._reschedule()

    @property
    def gcs_address(self) -> tuple[str, int] | None:
        """The bound ``(host, port)`` of the ground-station link's socket (``None``: no such link)."""
        if self.gcs_transport is None:
            return None
        host, port = self.gcs_transport.get_extra_info("sockname")[:2]
        return host, port

    def _received_gcs(self, data: bytes, addr: tuple[Any, ...]) -> None:
        self.datagrams_in += 1
        from_link = (addr[0], addr[1]) == self.gcs_remote
        if not from_link:
            self.foreign_datagrams += 1
        self._deliver(data, from_link)

    @property
    def local_address(self) -> tuple[str, int]:
        """The bound ``(host, port)`` of the vehicle's socket."""
        assert self.transport is not None, "endpoint not started"
        host, port = self.transport.get_extra_info("sockname")[:2]
        return host, port

    def _received(self, data: bytes, addr: tuple[Any, ...]) -> None:
        if self._on_datagram is not None:
            self._on_datagram(self, data, addr)
        else:
            self.feed(data, addr)

    def feed(self, data: bytes, addr: tuple[Any, ...]) -> None:
        """Give the vehicle one datagram from ``addr`` (see the module docstring for who it answers)."""
        self.datagrams_in += 1
        addr = (addr[0], addr[1])
        v = self.vehicle
        if self.default_remote is not None:  # a configured remote: never re-targeted
            from_link = addr == self.remote
            if not from_link:
                self.foreign_datagrams += 1
            self._deliver(data, from_link)
            return
        from_link = self.latched and addr == self.remote
        if not from_link:
            self.foreign_datagrams += 1
        try:
            out = v.receive_bytes(data, self.clock.now(), from_link=from_link)
        except Exception:
            self._failed("receive")
            out = []
        if not from_link and (v.last_datagram_signed if v.signing else (v.last_datagram_valid and not self.latched)):
            self.remote, self.latched = addr, True  # the first valid sender; with signing: the latest signed one
        self._send(out)
        self._reschedule()

    def _deliver(self, data: bytes, from_link: bool) -> None:
        try:
            out = self.vehicle.receive_bytes(data, self.clock.now(), from_link=from_link)
        except Exception:
            self._failed("receive")
            out = []
        self._send(out)
        self._reschedule()

    def _failed(self, what: str) -> None:
        self.tick_errors += 1
        if self.tick_errors == 1:
            logger.exception("UAV %d: the mock vehicle raised in %s (counted in tick_errors; it carries on)",
                             self.vehicle.system_id, what)

    def poke(self) -> None:
        """Tick now (after a programmatic change such as a fault) and reschedule."""
        try:
            self._send(self.vehicle.tick(self.clock.now()))
        except Exception:
            self._failed("tick")
        self._reschedule(force=True)

    def _send(self, datagrams: list[bytes]) -> None:
        t = self.transport
        if t is None or not datagrams:
            return
        remote = self.remote
        gt, gremote = self.gcs_transport, self.gcs_remote
        for d in datagrams:
            if remote is not None:
                try:
                    t.sendto(d, remote)
                except OSError:
                    pass
            if gt is not None and gremote is not None:
                try:
                    gt.sendto(d, gremote)
                except OSError:
                    pass
        self.datagrams_out += len(datagrams)

    def _on_timer(self) -> None:
        self._timer = None
        self._timer_when = math.inf
        if self.transport is None:
            return
        try:
            self._send(self.vehicle.tick(self.clock.now()))
        except Exception:  # one bad tick must not end the telemetry: count it, go on
            self._failed("tick")
        self._reschedule()

    def _reschedule(self, force: bool = False) -> None:
        if self.transport is None:
            return
        try:
            deadline = float(self.vehicle.next_deadline())
        except Exception:
            self._failed("next_deadline")
            deadline = math.nan
        if math.isnan(deadline):  # never: tick again soon rather than never
            deadline = self.clock.now() + self.vehicle.config.speedup * 0.05
        if math.isinf(deadline):
            if self._timer is not None and force:
                self._timer.cancel()
                self._timer, self._timer_when = None, math.inf
            return
        loop = self.clock.loop
        when = max(self.clock.wall_time(deadline), loop.time() + MIN_WALL_TICK_S)
        if self._timer is not None:
            if self._timer_when <= when + 1e-4 and not force:
                return
            self._timer.cancel()
        self._timer = loop.call_at(when, self._on_timer)
        self._timer_when = when

    def close(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        if self.transport is not None:
            self.transport.close()
            self.transport = None
        if self.gcs_transport is not None:
            self.gcs_transport.close()
            self.gcs_transport = None


def free_udp_ports(count: int, host: str = "127.0.0.1") -> list[int]:
    """``count`` distinct UDP ports that were free on ``host`` a moment ago (bound together, then released)."""
    socks = []
    try:
        for _ in range(count):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((host, 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()

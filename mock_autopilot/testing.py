"""Test helpers: a sans-IO harness around :class:`MockVehicle` and a small asyncio pymavlink client.

:class:`VehicleHarness` plays the ground station against one sans-IO vehicle with no sockets:
it encodes messages with a pymavlink ``MAVLink`` object, feeds the bytes and a sim time, and
decodes what comes back. :class:`MavlinkClient` is a non-blocking UDP client (it listens, like
pymavlink's ``udpin:``) for tests over loopback; it never uses mavutil's blocking ``recv``.
"""

from __future__ import annotations

import asyncio
import collections
import math
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from skymason.mock_autopilot.vehicle import MockVehicle

__all__ = ["VehicleHarness", "MavlinkClient", "decode_datagrams", "GCS_SYSTEM_ID", "GCS_COMPONENT_ID"]

GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = mavlink2.MAV_COMP_ID_MISSIONPLANNER


def _fresh_parser(mav: Any) -> None:
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink2.HEADER_LEN_V1 + 2


def decode_datagrams(parser: Any, datagrams: list[bytes]) -> list[Any]:
    """Decode each datagram on its own with ``parser`` (a pymavlink ``MAVLink``); bad data is skipped."""
    out = []
    for d in datagrams:
        _fresh_parser(parser)
        chunk = d
        for _ in range(64):
            m = parser.parse_char(chunk)
            chunk = b""
            if m is None:
                break
            if m.get_type() != "BAD_DATA":
                out.append(m)
    return out


class VehicleHarness:
    """Drive a sans-IO :class:`MockVehicle` as a GCS would, in sim time.

    ``now`` is the harness's sim clock (seconds). :meth:`send` delivers one message at ``now``,
    :meth:`run` ticks the vehicle at its deadlines for ``seconds`` of sim time; both return
    and record (in :attr:`received`) the decoded replies.
    """

    def __init__(self, vehicle: MockVehicle, *, now_s: float = 0.0):
        self.vehicle = vehicle
        self.now = now_s
        self.gcs = mavlink2.MAVLink(None, srcSystem=GCS_SYSTEM_ID, srcComponent=GCS_COMPONENT_ID)
        self.parser = mavlink2.MAVLink(None, srcSystem=GCS_SYSTEM_ID, srcComponent=GCS_COMPONENT_ID)
        self.parser.robust_parsing = True
        self.received: list[Any] = []

    def encode(self, msg: Any) -> bytes:
        buf: bytes = msg.pack(self.gcs)
        self.gcs.seq = (self.gcs.seq + 1) & 0xFF
        return buf

    def feed(self, data: bytes) -> list[Any]:
        """Deliver raw bytes (one datagram) at ``now``."""
        msgs = decode_datagrams(self.parser, self.vehicle.receive_bytes(data, self.now))
        self.received.extend(msgs)
        return msgs

    def send(self, msg: Any) -> list[Any]:
        """Deliver one pymavlink message at ``now``; returns the decoded replies."""
        return self.feed(self.encode(msg))

    def command(self, command: int, *params: float, target_system: int | None = None, target_component: int = 1,
                confirmation: int = 0) -> Any:
        """Send a COMMAND_LONG and return its COMMAND_ACK (or ``None``)."""
        p = list(params) + [0.0] * (7 - len(params))
        ts = self.vehicle.system_id if target_system is None else target_system
        replies = self.send(self.gcs.command_long_encode(ts, target_component, command, confirmation, *p))
        return next((m for m in replies if m.get_type() == "COMMAND_ACK" and m.command == command), None)

    def command_int(self, command: int, frame: int, p1: float, p2: float, p3: float, p4: float, x: int, y: int, z: float) -> Any:
        replies = self.send(self.gcs.command_int_encode(self.vehicle.system_id, 1, frame, command, 0, 0, p1, p2, p3, p4, x, y, z))
        return next((m for m in replies if m.get_type() == "COMMAND_ACK" and m.command == command), None)

    def run(self, seconds: float, *, max_step_s: float = math.inf) -> list[Any]:
        """Tick the vehicle at its deadlines (at most ``max_step_s`` apart) for ``seconds`` of sim time."""
        end = self.now + seconds
        got: list[Any] = []
        while True:
            t = min(self.vehicle.next_deadline(), self.now + max_step_s, end)
            self.now = max(self.now, t)
            msgs = decode_datagrams(self.parser, self.vehicle.tick(self.now))
            got.extend(msgs)
            if self.now >= end:
                break
        self.received.extend(got)
        return got

    def run_until(self, predicate: Callable[[], bool], *, timeout_s: float, step_s: float = 0.5) -> bool:
        """Run until ``predicate()`` holds (checked every ``step_s``) or ``timeout_s`` sim seconds pass."""
        end = self.now + timeout_s
        while self.now < end:
            if predicate():
                return True
            self.run(min(step_s, end - self.now))
        return predicate()


class _Proto(asyncio.DatagramProtocol):
    def __init__(self, client: MavlinkClient):
        self.client = client

    def datagram_received(self, data: bytes, addr: tuple[Any, ...]) -> None:
        self.client._received(data, addr)

    def error_received(self, exc: Exception) -> None:
        pass


class MavlinkClient:
    """A listening asyncio MAVLink client (GCS 255/190) for loopback tests.

    It remembers the source address of every system it hears and sends to a system at that
    address. :meth:`recv_match` waits for the next matching message, without blocking the loop.
    """

    def __init__(self, *, system_id: int = GCS_SYSTEM_ID, component_id: int = GCS_COMPONENT_ID, history: int = 20000):
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.parser = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.parser.robust_parsing = True
        self.addresses: dict[int, tuple[str, int]] = {}
        self.history: collections.deque[Any] = collections.deque(maxlen=history)
        self._waiters: list[tuple[Callable[[Any], bool], asyncio.Future[Any]]] = []
        self.transport: asyncio.DatagramTransport | None = None

    async def listen(self, host: str, port: int) -> MavlinkClient:
        """Bind ``host:port`` (the port the vehicles send to)."""
        loop = asyncio.get_running_loop()
        self.transport, _ = await loop.create_datagram_endpoint(lambda: _Proto(self), local_addr=(host, port))
        return self

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()
            self.transport = None
        for _, fut in self._waiters:
            if not fut.done():
                fut.cancel()
        self._waiters.clear()

    def _received(self, data: bytes, addr: tuple[Any, ...]) -> None:
        for m in decode_datagrams(self.parser, [data]):
            self.addresses[m.get_srcSystem()] = (addr[0], addr[1])
            self.history.append(m)
            if self._waiters:
                keep = []
                for pred, fut in self._waiters:
                    if fut.done():
                        continue
                    if pred(m):
                        fut.set_result(m)
                    else:
                        keep.append((pred, fut))
                self._waiters = keep

    def send(self, msg: Any, system_id: int) -> None:
        """Send ``msg`` to the address system ``system_id`` was last heard from."""
        assert self.transport is not None, "client not listening"
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        self.transport.sendto(buf, self.addresses[system_id])

    def send_raw(self, data: bytes, system_id: int) -> None:
        assert self.transport is not None, "client not listening"
        self.transport.sendto(data, self.addresses[system_id])

    async def recv_match(self, type: str | tuple[str, ...] | None = None, *, sysid: int | None = None,
                         condition: Callable[[Any], bool] | None = None, timeout: float = 5.0) -> Any:
        """The next message of ``type`` from ``sysid`` satisfying ``condition``; :class:`TimeoutError` after ``timeout`` s."""
        types = (type,) if isinstance(type, str) else type

        def pred(m: Any) -> bool:
            return ((types is None or m.get_type() in types) and (sysid is None or m.get_srcSystem() == sysid)
                    and (condition is None or condition(m)))

        fut = asyncio.get_running_loop().create_future()
        self._waiters.append((pred, fut))
        return await asyncio.wait_for(fut, timeout)

    async def wait_heartbeats(self, system_ids: set[int], timeout: float = 5.0) -> None:
        """Wait until a HEARTBEAT of every system in ``system_ids`` has been heard."""
        seen: set[int] = {m.get_srcSystem() for m in self.history if m.get_type() == "HEARTBEAT"}
        while not system_ids <= seen:
            m = await self.recv_match("HEARTBEAT", timeout=timeout)
            seen.add(m.get_srcSystem())

    async def command_long(self, system_id: int, command: int, *params: float, timeout: float = 3.0, retries: int = 3) -> Any:
        """Send a COMMAND_LONG (resending with confirmation 1, 2, ... on timeout) and return its COMMAND_ACK."""
        p = list(params) + [0.0] * (7 - len(params))
        for confirmation in range(retries + 1):
            fut = asyncio.ensure_future(self.recv_match("COMMAND_ACK", sysid=system_id, condition=lambda m: m.command == command, timeout=timeout))
            await asyncio.sleep(0)
            self.send(self.mav.command_long_encode(system_id, 1, command, confirmation, *p), system_id)
            try:
                return await fut
            except TimeoutError:
                continue
        raise TimeoutError(f"no COMMAND_ACK for command {command} from system {system_id}")

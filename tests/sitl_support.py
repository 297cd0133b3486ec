"""What the ArduPilot SITL tier (``tests/test_sitl_*.py``) watches the firmware with.

:class:`FirmwareWatch` listens on each instance's own extra link (SERIAL2, not the mission's):
it asks GLOBAL_POSITION_INT at 10 Hz (MAV_CMD_SET_MESSAGE_INTERVAL) and records it, with every
HEARTBEAT and STATUSTEXT; it can set parameters (the SIM_ failures). Separation is then measured
from the firmware's own positions (:meth:`FirmwareWatch.separation`), and landed / disarmed
from its HEARTBEAT and relative altitude.

:class:`UdpRelay` sits between one instance's SERIAL0 and the mission and drops everything,
both ways, while :attr:`UdpRelay.dropping` is set: a link outage.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from skymason.planner.separation import Separation
from skymason.vehicles.geo import GeoOrigin, global_to_ned

WATCH_SYSID = 245
"""The watcher's own system id (not 255, ArduPilot's MAV_GCS_SYSID: it is no ground station)."""


@dataclass
class Sample:
    t: float
    """Wall-clock seconds (time.monotonic)."""
    ned: tuple[float, float, float]
    relative_alt_m: float


@dataclass
class Heartbeat:
    t: float
    base_mode: int
    custom_mode: int
    system_status: int

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)


@dataclass
class _Link(asyncio.DatagramProtocol):
    uav: int
    watch: FirmwareWatch
    parser: Any = None
    transport: Any = None
    addr: Any = None
    positions: list[Sample] = field(default_factory=list)
    heartbeats: list[Heartbeat] = field(default_factory=list)
    texts: list[tuple[float, str]] = field(default_factory=list)
    params: dict[str, float] = field(default_factory=dict)

    def connection_made(self, transport: Any) -> None:
        self.transport = transport
        self.parser = mav.MAVLink(None, srcSystem=WATCH_SYSID, srcComponent=mav.MAV_COMP_ID_ONBOARD_COMPUTER)
        self.parser.robust_parsing = True

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.addr = addr
        try:
            msgs = self.parser.parse_buffer(data) or []
        except Exception:
            return
        now = time.monotonic()
        for m in msgs:
            kind = m.get_type()
            if kind == "GLOBAL_POSITION_INT" and (m.lat or m.lon):  # 0, 0: no position estimate yet
                ned = global_to_ned(self.watch.origin, m.lat / 1e7, m.lon / 1e7, m.alt / 1000.0)
                self.positions.append(Sample(now, (ned.north_m, ned.east_m, ned.down_m), m.relative_alt / 1000.0))
            elif kind == "HEARTBEAT" and m.get_srcComponent() == 1:
                self.heartbeats.append(Heartbeat(now, m.base_mode, m.custom_mode, m.system_status))
            elif kind == "STATUSTEXT":
                self.texts.append((now, m.text))
            elif kind == "PARAM_VALUE":
                self.params[m.param_id] = m.param_value

    def send(self, msg: Any) -> None:
        if self.transport is not None and self.addr is not None:
            self.transport.sendto(msg.pack(self.parser), self.addr)


class FirmwareWatch:
    """Watches SITL instances over their own links: ``ports[k - 1]`` is where UAV k's extra
    serial port sends (``SitlFleet(serial2=ports)``); positions converted around ``origin``."""

    def __init__(self, ports: Sequence[int], origin: GeoOrigin, host: str = "127.0.0.1") -> None:
        self.ports = list(ports)
        self.origin = origin
        self.host = host
        self.links: list[_Link] = []
        self._task: asyncio.Task[None] | None = None

    async def __aenter__(self) -> FirmwareWatch:
        loop = asyncio.get_running_loop()
        for k, port in enumerate(self.ports, start=1):
            link = _Link(k, self)
            await loop.create_datagram_endpoint(lambda link=link: link, local_addr=(self.host, port))
            self.links.append(link)
        self._task = asyncio.ensure_future(self._keep_streaming())
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        for link in self.links:
            if link.transport is not None:
                link.transport.close()

    async def _keep_streaming(self) -> None:
        """Ask for GLOBAL_POSITION_INT at 10 Hz until it flows (again after a restart)."""
        while True:
            now = time.monotonic()
            for link in self.links:
                link.send(mav.MAVLink_heartbeat_message(mav.MAV_TYPE_ONBOARD_CONTROLLER, mav.MAV_AUTOPILOT_INVALID,
                                                        0, 0, mav.MAV_STATE_ACTIVE, 3))
                if not link.positions or now - link.positions[-1].t > 1.0:
                    link.send(mav.MAVLink_command_long_message(
                        link.uav, 1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                        mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 100000, 0, 0, 0, 0, 0))
            await asyncio.sleep(0.5)

    def link(self, k: int) -> _Link:
        return self.links[k - 1]

    async def wait_streaming(self, timeout_s: float = 30.0) -> None:
        """Until every watched instance streams its position."""
        deadline = time.monotonic() + timeout_s
        while not all(link.positions for link in self.links):
            if time.monotonic() > deadline:
                raise TimeoutError(f"no GLOBAL_POSITION_INT from UAV(s) {[lk.uav for lk in self.links if not lk.positions]}")
            await asyncio.sleep(0.2)

    async def set_param(self, k: int, name: str, value: float, timeout_s: float = 10.0) -> None:
        """PARAM_SET on UAV k until its PARAM_VALUE echoes ``value``."""
        link = self.link(k)
        link.params.pop(name, None)
        deadline = time.monotonic() + timeout_s
        while link.params.get(name) != value:
            if time.monotonic() > deadline:
                raise TimeoutError(f"UAV {k} did not take {name} = {value}")
            link.send(mav.MAVLink_param_set_message(k, 1, name.encode(), value, mav.MAV_PARAM_TYPE_REAL32))
            await asyncio.sleep(0.3)

    def landed_and_disarmed(self, k: int, within_s: float = 5.0) -> bool:
        """UAV k's last HEARTBEAT (no older than ``within_s``) says disarmed and it is on the ground (< 0.3 m)."""
        link = self.link(k)
        if not link.heartbeats or not link.positions:
            return False
        hb = link.heartbeats[-1]
        return (time.monotonic() - hb.t < within_s and not hb.armed
                and abs(link.positions[-1].relative_alt_m) < 0.3)

    async def wait_landed_and_disarmed(self, uavs: Sequence[int], timeout_s: float) -> list[int]:
        """Wait until each of ``uavs`` is landed and disarmed; returns those that are not by then."""
        deadline = time.monotonic() + timeout_s
        while True:
            left = [k for k in uavs if not self.landed_and_disarmed(k)]
            if not left or time.monotonic() > deadline:
                return left
            await asyncio.sleep(0.25)

    def max_relative_alt(self, k: int, since: float = 0.0) -> float:
        return max((s.relative_alt_m for s in self.link(k).positions if s.t >= since), default=float("nan"))

    def separation(self, sep: Separation, since: float = 0.0, bin_s: float = 0.2,
                   detail: list[Any] | None = None) -> tuple[int, float]:
        """Separation losses (pairs entering an overlap, counted once per entry) and the least
        distance-to-overlap metric (min horizontal distance while vertically within the height),
        from the firmware's positions after ``since``, paired in bins of ``bin_s`` wall seconds.
        Only UAVs in the air (more than 0.3 m above home) have a protected volume: one on the
        ground (not yet up, landed, or put down by its failsafe) is not counted."""
        tracks: list[dict[int, tuple[float, float, float]]] = []
        for link in self.links:
            bins: dict[int, tuple[float, float, float]] = {}
            for s in link.positions:
                if s.t >= since and s.relative_alt_m > 0.3:
                    bins[int(s.t / bin_s)] = s.ned
                elif s.t >= since:
                    bins.pop(int(s.t / bin_s), None)
            tracks.append(bins)
        losses, min_h = 0, math.inf
        for i in range(len(tracks)):
            for j in range(i + 1, len(tracks)):
                inside = False
                for b in sorted(set(tracks[i]) & set(tracks[j])):
                    a, c = tracks[i][b], tracks[j][b]
                    h = math.hypot(a[0] - c[0], a[1] - c[1])
                    vertical = abs(a[2] - c[2]) < sep.height_m
                    if vertical:
                        min_h = min(min_h, h)
                    now_inside = vertical and h < sep.horizontal_m
                    if now_inside and not inside:
                        losses += 1
                        if detail is not None:
                            detail.append((round(b * bin_s - since, 1), i + 1, j + 1, a, c))
                    inside = now_inside
        return losses, min_h


class _End(asyncio.DatagramProtocol):
    def __init__(self, relay: UdpRelay, side: str) -> None:
        self.relay, self.side = relay, side
        self.transport: Any = None

    def connection_made(self, transport: Any) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.relay._received(self.side, data, addr)


class UdpRelay:
    """Between a SITL instance (which sends to :attr:`vehicle_port`) and a mission listening on
    ``mission_port``; while :attr:`dropping` is set, nothing passes either way."""

    def __init__(self, vehicle_port: int, mission_port: int, host: str = "127.0.0.1") -> None:
        self.vehicle_port, self.mission_port, self.host = vehicle_port, mission_port, host
        self.dropping = False
        self.dropped = 0
        self._vehicle_addr: Any = None
        self._v: _End | None = None
        self._m: _End | None = None

    async def __aenter__(self) -> UdpRelay:
        loop = asyncio.get_running_loop()
        _, self._v = await loop.create_datagram_endpoint(lambda: _End(self, "vehicle"),
                                                         local_addr=(self.host, self.vehicle_port))
        _, self._m = await loop.create_datagram_endpoint(lambda: _End(self, "mission"), local_addr=(self.host, 0))
        return self

    async def __aexit__(self, *exc: object) -> None:
        for end in (self._v, self._m):
            if end is not None and end.transport is not None:
                end.transport.close()

    def _received(self, side: str, data: bytes, addr: Any) -> None:
        if self.dropping:
            self.dropped += 1
            return
        assert self._v is not None and self._m is not None
        if side == "vehicle":
            self._vehicle_addr = addr
            self._m.transport.sendto(data, (self.host, self.mission_port))
        elif self._vehicle_addr is not None:
            self._v.transport.sendto(data, self._vehicle_addr)

    async def outage(self, duration_s: float) -> None:
        """Drop everything for ``duration_s`` wall seconds."""
        self.dropping = True
        try:
            await asyncio.sleep(duration_s)
        finally:
            self.dropping = False

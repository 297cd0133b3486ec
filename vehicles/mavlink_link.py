"""An asyncio MAVLink link: pymavlink's codec over non-blocking UDP, TCP or serial.

One :class:`MavlinkLink` serves any number of vehicles: incoming packets are demultiplexed by
source system id, and each vehicle's :class:`SystemState` holds its latest telemetry and
command acknowledgements. Nothing blocks the event loop: sockets are asyncio transports and
pymavlink is used only as a codec (``MAVLink.parse_buffer`` and ``msg.pack``); mavutil's
blocking ``recv_match`` is never called.

Connection strings (pymavlink's spellings):

``udpin:HOST:PORT`` (or ``udp:``)  listen on HOST:PORT; reply to the address each system was
                                    last heard from (how a GCS talks to PX4 SITL on 14540);
``udpout:HOST:PORT``                send to HOST:PORT from an ephemeral local port;
``tcp:HOST:PORT``                   connect to a TCP server (ArduPilot SITL's 5760);
``serial:/dev/ttyUSB0:57600`` or ``/dev/ttyUSB0,57600``   a serial port (termios, raw, 8N1).

MAVLink 2 signing: pass ``signing_key`` (32 bytes, or 64 hex digits or a passphrase, as
:func:`skymason.vehicles.signing.parse_signing_key` reads them) to sign every outgoing packet and to drop
unsigned, badly signed, replayed and stale incoming ones (:attr:`MavlinkLink.signing_stats`
counts them; ``accept_unsigned=True`` lets unsigned ones through, never badly signed ones).

Addresses (``udpin``): the link binds each system id to the address it heard it from first
and answers it there. Without signing the binding never moves: a packet with that id from
another address (a *stranger*) is refused, neither acted upon nor fed into the system's
state (its autopilot HEARTBEATs still reveal a duplicate system id, below). Each stranger is
logged once (a warning naming both addresses), counted in :attr:`MavlinkLink.stats` and kept
in :attr:`SystemState.refused_from`; :meth:`MavlinkLink.refused_note` says it in the
vehicle's "lost" message when the bound address has gone silent. A vehicle that restarts
onto a new source port (SITL restarted) therefore needs either signing (an authentic packet
moves the binding at once) or ``allow_readdress=True`` (``--allow-readdress``: the old
behaviour, the binding follows a new address once the bound one has been silent for
:attr:`MavlinkLink.readdress_after_s`). A companion computer sending as the vehicle's id from
a socket of its own (a grasp sensor) is a stranger too: route it through the vehicle's link
(mavlink-router, MAVProxy). ``udpout`` sockets are connected (the kernel delivers
only the peer's datagrams); TCP and serial links have no addresses: there only the boot
clocks tell two senders apart (:class:`~skymason.vehicles.startup.BootClockWatch`).
:meth:`MavlinkLink.heard_ids` lists the vehicle ids heard and their addresses.

A good MAVLink citizen: an open link sends a ground-station HEARTBEAT (MAV_TYPE_GCS) once a
second of mission time to every vehicle it has heard, as QGroundControl and MAVProxy do
(autopilots' data-link failsafes count on it). Two senders of autopilot HEARTBEATs with one
system id at two addresses are a *duplicate system id*: :attr:`SystemState.duplicate` names
both addresses, and the vehicle adapter refuses to fly it.

Time: every timeout is in mission seconds of the given :class:`~skymason.vehicles.clock.Clock`, so a
link to a mock running K times faster than real time uses the same scaled clock.
"""

from __future__ import annotations

import asyncio
import logging
import os
import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from skymason.planner.errors import SkymasonError
from skymason.vehicles.clock import Clock
from skymason.vehicles.signing import MavlinkSigner, SignatureVerifier, SigningKeyError, parse_signing_key
from skymason.vehicles.startup import BootClockWatch

__all__ = ["MavlinkLink", "SystemState", "RefusedSender", "LinkError", "parse_connection_string", "Endpoint",
           "GCS_SYSTEM_ID", "READDRESS_HINT", "is_vehicle_heartbeat"]

logger = logging.getLogger(__name__)

GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = mavlink2.MAV_COMP_ID_MISSIONPLANNER
IN_PROGRESS_TIMEOUT_S = 30.0
"""How long a command answered IN_PROGRESS is waited for (mission seconds) before
:meth:`MavlinkLink.command` gives up on its final answer (PX4's gripper: PD_GRIPPER_TO, 3 s)."""
DUPLICATE_WAIT_S = 5.0
"""How long a TEMPORARILY_REJECTED to a resent command is held back (mission seconds) in case it
answered a duplicate of a command in progress and the final answer is still to come."""
_MAX_KEYS = 64  # per system: COMMAND_ACKs (by command id) and NAMED_VALUE_INTs (by name) kept
_MAX_TYPES = 64  # per system: latest messages kept, by type (the least recently heard type goes first)
_MAX_STRANGERS = 16  # per system: refused sender addresses kept (the least recently heard goes first)
_MAX_WARNED = 1024  # (system id, address) pairs warned about, per link: a port-hopping sender cannot flood the log

READDRESS_HINT = ("a vehicle restarted onto a new port (SITL restarted) needs --allow-readdress "
                  "(MavlinkLink(allow_readdress=True)) or MAVLink signing (--signing-key)")
"""What the refusal of a stranger tells the user to do if the stranger is the vehicle itself."""


class LinkError(SkymasonError):
    """A link could not be opened or used (bad connection string, port in use...)."""


@dataclass(frozen=True, slots=True)
class Endpoint:
    kind: str  # "udpin", "udpout", "tcp", "serial"
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 57600


def parse_connection_string(url: str) -> Endpoint:
    """Parse a pymavlink-style connection string.

    >>> parse_connection_string("udpin:127.0.0.1:14540")
    Endpoint(kind='udpin', host='127.0.0.1', port=14540, device='', baud=57600)
    >>> parse_connection_string("/dev/ttyACM0,115200").baud
    115200
    """
    m = re.fullmatch(r"(udpin|udp|udpout|tcp):([^:]+):(\d+)", url.strip())
    if m:
        kind = "udpin" if m[1] == "udp" else m[1]
        if int(m[3]) > 65535:
            raise LinkError(f"bad connection string {url!r}: port {m[3]} is above 65535")
        return Endpoint(kind, m[2], int(m[3]))
    m = re.fullmatch(r"serial:([^:,]+)(?:[:,](\d+))?", url.strip()) or re.fullmatch(r"(/dev/[^,:]+)(?:[,:](\d+))?", url.strip())
    if m:
        return Endpoint("serial", device=m[1], baud=int(m[2] or 57600))
    raise LinkError(f"bad connection string {url!r}: use udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or serial:DEVICE:BAUD")


@dataclass(slots=True)
class RefusedSender:
    """A stranger: an address that sent as a system id bound to another address, refused.
    Times are mission seconds."""

    first_s: float
    last_s: float
    packets: int = 0


@dataclass
class SystemState:
    """What the link knows of one remote system (a vehicle). Times are mission seconds."""

    system_id: int
    last_heard_s: float = float("-inf")
    heartbeat: Any = None
    messages: dict[str, Any] = field(default_factory=dict)  # latest message of each type
    address: tuple[str, int] | None = None
    address_heard_s: float = float("-inf")  # last packet from ``address``
    refused_from: dict[tuple[str, int], RefusedSender] = field(default_factory=dict)  # strangers, see the module docstring
    changed: asyncio.Event = field(default_factory=asyncio.Event)
    acks: dict[int, Any] = field(default_factory=dict)  # command id -> last COMMAND_ACK
    tunnel: list[Any] = field(default_factory=list)  # TUNNEL messages since last read
    statustext: list[str] = field(default_factory=list)  # the last STATUSTEXT lines, oldest first
    heartbeat_from: dict[tuple[str, int], float] = field(default_factory=dict)  # address -> last autopilot HEARTBEAT
    duplicate: tuple[tuple[str, int], tuple[str, int]] | None = None  # two addresses sending as this id
    named_ints: dict[str, tuple[int, int]] = field(default_factory=dict)  # NAMED_VALUE_INT name -> (value, arrival no.)
    ack_arrival: dict[int, int] = field(default_factory=dict)  # command id -> arrival no. of its last COMMAND_ACK
    arrivals: int = 0  # messages received from this system, in order
    boot_clock: BootClockWatch = field(default_factory=BootClockWatch)  # two senders as one id, by time_boot_ms


def _signed(msg: Any) -> bool:
    """Whether ``msg`` came in a signed MAVLink 2 packet (incompat flag 0x01)."""
    header = getattr(msg, "_header", None)
    return header is not None and bool(header.incompat_flags & mavlink2.MAVLINK_IFLAG_SIGNED)


def _addr(a: tuple[str, int] | None) -> str:
    return "no address" if a is None else f"{a[0]}:{a[1]}"


class _Udp(asyncio.DatagramProtocol):
    def __init__(self, link: MavlinkLink) -> None:
        self.link = link

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.link._feed(data, addr)

    def error_received(self, exc: Exception) -> None:  # e.g. ICMP port unreachable: peer not up yet
        pass


class _Stream(asyncio.Protocol):
    def __init__(self, link: MavlinkLink) -> None:
        self.link = link

    def data_received(self, data: bytes) -> None:
        self.link._feed(data, None)

    def connection_lost(self, exc: Exception | None) -> None:
        self.link._closed = True



def is_vehicle_heartbeat(msg: Any) -> bool:
    """A HEARTBEAT from a vehicle's autopilot: not a ground station's (MAV_TYPE_GCS) nor any
    other component's that is no flight controller (MAV_AUTOPILOT_INVALID: a companion
    computer, a camera, a site process). An autopilot routes MAVLink between its ports:
    ArduPilot forwards the heartbeats heard on SERIAL1/SERIAL2 out of SERIAL0, so the
    mission's link hears every system on the vehicle's other links too.

    >>> hb = mavlink2.MAVLink_heartbeat_message
    >>> is_vehicle_heartbeat(hb(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0, 3))
    True
    >>> is_vehicle_heartbeat(hb(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    False
    """
    return bool(msg.type != mavlink2.MAV_TYPE_GCS and msg.autopilot != mavlink2.MAV_AUTOPILOT_INVALID)

class MavlinkLink:
    """One MAVLink connection shared by the vehicles behind it (see the module docstring)."""

    def __init__(self, url: str, clock: Clock, *, signing_key: bytes | str | None = None, accept_unsigned: bool = False,
                 source_system: int = GCS_SYSTEM_ID, source_component: int = GCS_COMPONENT_ID,
                 allow_readdress: bool = False) -> None:
        self.url = url
        self.endpoint = parse_connection_string(url)
        self.clock = clock
        self.mav = mavlink2.MAVLink(None, srcSystem=source_system, srcComponent=source_component)  # encoder
        self._rx = mavlink2.MAVLink(None, srcSystem=source_system, srcComponent=source_component)  # decoder, no key
        self._rx.robust_parsing = True
        self._signer: MavlinkSigner | None = None
        self._verifier: SignatureVerifier | None = None
        if signing_key is not None:
            try:
                key = parse_signing_key(signing_key)
            except SigningKeyError as exc:
                raise LinkError(str(exc)) from None
            self._signer = MavlinkSigner(self.mav, key, link_id=0, wall_clock=time.time)
            self._verifier = SignatureVerifier(key, wall_clock=time.time, accept_unsigned=accept_unsigned)
        self.allow_readdress = allow_readdress
        self.readdress_after_s = 3.0  # mission seconds of silence of the bound address (allow_readdress only)
        self.refused_packets = 0
        self.refused_senders = 0
        self.readdressed = 0
        self._warned: set[tuple[int, tuple[str, int]]] = set()
        self.systems: dict[int, SystemState] = {}
        self._transport: Any = None
        self._write: Callable[[bytes, tuple[str, int] | None], object] | None = None
        self._serial_fd: int | None = None
        self._closed = False
        self.bad_packets = 0
        self.packets_in = 0
        self.packets_out = 0
        self._any_heard = asyncio.Event()
        self._heartbeat_task: asyncio.Task[None] | None = None
        self.heartbeat_period_s = 1.0
        self.on_message: Callable[[SystemState, Any], None] | None = None
        """Told of every message accepted into a system's state (``(state, message)``), e.g. a
        site process reacting at once; an exception of it refuses the message: counted in
        ``refused_messages``, logged in one line (once per system id and message type), never raised."""
        self.refused_messages = 0
        self._refused_warned: set[tuple[int, str]] = set()

    # -- opening and closing ------------------------------------------------------------------
    async def open(self) -> MavlinkLink:
        loop = asyncio.get_running_loop()
        ep = self.endpoint
        try:
            if ep.kind == "udpin":
                self._transport, _ = await loop.create_datagram_endpoint(lambda: _Udp(self), local_addr=(ep.host, ep.port))
                self._write = self._write_udpin
            elif ep.kind == "udpout":
                self._transport, _ = await loop.create_datagram_endpoint(lambda: _Udp(self), remote_addr=(ep.host, ep.port))
                self._write = lambda data, addr: self._transport.sendto(data)
            elif ep.kind == "tcp":
                self._transport, _ = await loop.create_connection(lambda: _Stream(self), ep.host, ep.port)
                self._write = lambda data, addr: self._transport.write(data)
            else:
                self._open_serial(loop)
        except OSError as exc:
            raise LinkError(f"cannot open {self.url}: {exc.strerror or exc}") from None
        self._heartbeat_task = asyncio.ensure_future(self._send_heartbeats())
        return self

    async def _send_heartbeats(self) -> None:
        """The ground-station HEARTBEAT, once a mission second, to every vehicle heard."""
        hb = self.mav.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
                                       mavlink2.MAV_STATE_ACTIVE)
        while self._write is not None and not self._closed:
            if self.systems or self.endpoint.kind != "udpin":
                try:
                    self.send(hb)
                except (LinkError, OSError):
                    pass
            await self.clock.sleep(self.heartbeat_period_s)

    def _open_serial(self, loop: asyncio.AbstractEventLoop) -> None:
        import termios
        import tty

        fd = os.open(self.endpoint.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        if os.isatty(fd):
            tty.setraw(fd)
            attrs = termios.tcgetattr(fd)
            speed = getattr(termios, f"B{self.endpoint.baud}", None)
            if speed is None:
                os.close(fd)
                raise LinkError(f"unsupported baud rate {self.endpoint.baud}")
            attrs[4] = attrs[5] = speed
            termios.tcsetattr(fd, termios.TCSANOW, attrs)
        self._serial_fd = fd
        loop.add_reader(fd, self._read_serial)
        self._write = lambda data, addr: os.write(fd, data)

    def _read_serial(self) -> None:
        assert self._serial_fd is not None
        try:
            data = os.read(self._serial_fd, 4096)
        except BlockingIOError:
            return
        except OSError:
            self._closed = True
            return
        if data:
            self._feed(data, None)

    def _write_udpin(self, data: bytes, addr: tuple[str, int] | None) -> None:
        if addr is None:  # broadcast to every known peer
            for a in {s.address for s in self.systems.values() if s.address}:
                self._transport.sendto(data, a)
        else:
            self._transport.sendto(data, addr)

    async def close(self) -> None:
        if self._heartbeat_task is not None:
            self._heartbeat_task.cancel()
            try:
                await self._heartbeat_task
            except asyncio.CancelledError:
                pass
            self._heartbeat_task = None
        if self._serial_fd is not None:
            asyncio.get_running_loop().remove_reader(self._serial_fd)
            os.close(self._serial_fd)
            self._serial_fd = None
        if self._transport is not None:
            self._transport.close()
            self._transport = None
            await asyncio.sleep(0)  # let the transport release its socket (the port can be reused at once)

    async def __aenter__(self) -> MavlinkLink:
        return await self.open()

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    # -- receiving ----------------------------------------------------------------------------
    def system(self, system_id: int) -> SystemState:
        s = self.systems.get(system_id)
        if s is None:
            s = self.systems[system_id] = SystemState(system_id)
        return s

    @property
    def signing(self) -> bool:
        return self._verifier is not None

    @property
    def signing_stats(self) -> dict[str, int] | None:
        """Verdicts on incoming packets with signing on (``ok``, ``unsigned``, ``bad_signature``,
        ``replayed``, ``stale``); ``None`` without signing."""
        return None if self._verifier is None else dict(self._verifier.stats)

    def _feed(self, data: bytes, addr: tuple[str, int] | None) -> None:
        try:
            msgs: list[Any] = self._rx.parse_buffer(data) or []  # decoded messages: their fields depend on the type
        except Exception:  # pymavlink raises MAVError (and others) on garbage: skip the datagram
            self.bad_packets += 1
            self._rx.buf, self._rx.buf_index = bytearray(), 0
            return
        now = self.clock.now()
        verifier = self._verifier
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                self.bad_packets += 1
                continue
            if verifier is not None and verifier.check(msg) != "ok":
                self.bad_packets += 1
                continue
            self.packets_in += 1
            sysid = msg.get_srcSystem()
            if sysid == self.mav.srcSystem:
                continue
            s = self.system(sysid)
            if addr is not None:
                if s.address is None:
                    s.address = addr
                elif addr != s.address:
                    if not self._may_readdress(s, msg, now):
                        self._refuse(s, msg, addr, now)
                        continue
                    self._readdress(s, addr, signed=verifier is not None)
                s.address_heard_s = now
            t = msg.get_type()
            if t == "HEARTBEAT":
                if msg.get_srcComponent() != mavlink2.MAV_COMP_ID_AUTOPILOT1 and s.heartbeat is not None:
                    continue
                s.heartbeat = msg
                if addr is not None and is_vehicle_heartbeat(msg):
                    self._check_duplicate(s, addr, now)
            elif t == "COMMAND_ACK":
                tgt = getattr(msg, "target_system", 0)
                if tgt not in (0, self.mav.srcSystem):
                    continue
                if msg.command not in s.acks and len(s.acks) >= _MAX_KEYS:
                    s.acks.pop(next(iter(s.acks)))
                s.acks[msg.command] = msg
                if msg.command not in s.ack_arrival and len(s.ack_arrival) >= _MAX_KEYS:
                    s.ack_arrival.pop(next(iter(s.ack_arrival)))
                s.ack_arrival[msg.command] = s.arrivals + 1
            elif t == "TUNNEL":
                s.tunnel.append(msg)
                if len(s.tunnel) > 64:
                    del s.tunnel[:-64]
            elif t == "NAMED_VALUE_INT":
                name = str(msg.name).rstrip("\x00")
                if name not in s.named_ints and len(s.named_ints) >= _MAX_KEYS:
                    s.named_ints.pop(next(iter(s.named_ints)))
                s.named_ints[name] = (int(msg.value), s.arrivals + 1)
            elif t == "GLOBAL_POSITION_INT":
                s.boot_clock.feed(msg.time_boot_ms, now)
            elif t == "STATUSTEXT":
                s.statustext.append(str(msg.text).rstrip("\x00"))
                del s.statustext[:-8]
            messages = s.messages
            if messages.pop(t, None) is None and len(messages) >= _MAX_TYPES:
                messages.pop(next(iter(messages)))  # the type not heard for longest: memory stays bounded
            messages[t] = msg
            s.arrivals += 1
            s.last_heard_s = now
            s.changed.set()
            self._any_heard.set()
            if self.on_message is not None:
                try:
                    self.on_message(s, msg)
                except Exception as exc:  # a peer's message our handler could not take: one line, no traceback
                    self.bad_packets += 1
                    self.refused_messages += 1
                    key = (sysid, t)
                    if key not in self._refused_warned and len(self._refused_warned) < _MAX_WARNED:
                        self._refused_warned.add(key)  # (once per sender and type: a flood is not a flood of lines)
                        logger.warning("%s: %s from system %d refused: %s", self.url, t, sysid, exc)

    def _may_readdress(self, s: SystemState, msg: Any, now: float) -> bool:
        """Whether ``msg``, with ``s``'s system id from another address than ``s.address``,
        moves the binding there: an authentic signed packet does; without signing, only with
        ``allow_readdress`` once the bound address has been silent for ``readdress_after_s``."""
        if self._verifier is not None and _signed(msg):  # (the verifier passed it: authentic)
            return True
        return self.allow_readdress and now - s.address_heard_s > self.readdress_after_s

    def _readdress(self, s: SystemState, addr: tuple[str, int], *, signed: bool) -> None:
        old = s.address
        s.address = addr
        s.refused_from.pop(addr, None)
        self.readdressed += 1
        how = "a signed packet" if signed else f"--allow-readdress, {self.readdress_after_s:g} s of silence"
        logger.log(logging.INFO if signed else logging.WARNING, "%s: system id %d moved from %s to %s (%s)",
                   self.url, s.system_id, _addr(old), _addr(addr), how)

    def _refuse(self, s: SystemState, msg: Any, addr: tuple[str, int], now: float) -> None:
        """A stranger's packet (see the module docstring): counted, its sender kept and warned
        about once; an autopilot HEARTBEAT of it still counts towards a duplicate system id."""
        self.refused_packets += 1
        r = s.refused_from.pop(addr, None)  # re-inserted last: the least recently heard goes first
        if r is None:
            r = RefusedSender(now, now)
            if len(s.refused_from) >= _MAX_STRANGERS:
                s.refused_from.pop(next(iter(s.refused_from)))
            key = (s.system_id, addr)
            if key not in self._warned:
                self.refused_senders += 1
                if len(self._warned) < _MAX_WARNED:
                    self._warned.add(key)
                    logger.warning("%s: refused packets from %s sending as system id %d, which this link heard first "
                                   "from %s: without MAVLink signing a vehicle's address never changes (%s)",
                                   self.url, _addr(addr), s.system_id, _addr(s.address), READDRESS_HINT)
        r.last_s = now
        r.packets += 1
        s.refused_from[addr] = r
        if msg.get_type() == "HEARTBEAT" and is_vehicle_heartbeat(msg):
            self._check_duplicate(s, addr, now)

    @property
    def stats(self) -> dict[str, int]:
        """Packet counts: ``packets_in`` (valid, accepted by signing), ``packets_out``,
        ``bad_packets`` (garbage, refused by signing), ``refused_packets`` (from strangers,
        see the module docstring), ``refused_senders`` (distinct stranger (system id,
        address) pairs), ``readdressed`` (bindings moved)."""
        return {"packets_in": self.packets_in, "packets_out": self.packets_out, "bad_packets": self.bad_packets,
                "refused_packets": self.refused_packets, "refused_senders": self.refused_senders,
                "readdressed": self.readdressed}

    def refused_note(self, system_id: int) -> str:
        """``""``, or ``"; "`` and a sentence naming the strangers refused as ``system_id``
        since its bound address was last heard: for the vehicle's "lost" message (a silent
        vehicle whose id another address claims is lost, not silently re-bound)."""
        s = self.systems.get(system_id)
        if s is None:
            return ""
        late = [a for a, r in s.refused_from.items() if r.last_s > s.address_heard_s]
        if not late:
            return ""
        who = ", ".join(_addr(a) for a in late[-3:]) + (f" and {len(late) - 3} more" if len(late) > 3 else "")
        return (f"; {who} sent as system id {system_id} since, refused: the link is bound to {_addr(s.address)} "
                f"({READDRESS_HINT})")

    def heard_ids(self) -> dict[int, tuple[str, int] | None]:
        """The system ids this link has heard vehicle HEARTBEATs from (:func:`is_vehicle_heartbeat`:
        an autopilot's, not a ground station's or a companion computer's), each with the address
        it is bound to (``None`` on TCP and serial links), in id order: the caller compares links
        (one id answering on two links is two vehicles with one id) and names the id a URL
        carries when it is not the expected one.

        >>> MavlinkLink("udpin:127.0.0.1:0", Clock()).heard_ids()
        {}
        """
        return {i: s.address for i, s in sorted(self.systems.items())
                if s.heartbeat is not None and is_vehicle_heartbeat(s.heartbeat)}

    def _check_duplicate(self, s: SystemState, addr: tuple[str, int], now: float) -> None:
        """Two addresses sending autopilot HEARTBEATs as one system id within 3 s of each other
        are two vehicles with one id (a vehicle that moved to a new port stops at the old)."""
        s.heartbeat_from[addr] = now
        recent = [a for a, t in s.heartbeat_from.items() if now - t <= 3.0]
        if len(recent) > 1 and s.duplicate is None:
            s.duplicate = (recent[0], recent[1])
        for a in [a for a, t in s.heartbeat_from.items() if now - t > 3.0]:
            del s.heartbeat_from[a]

    # -- sending ------------------------------------------------------------------------------
    def send(self, msg: Any, system_id: int | None = None) -> None:
        """Encode and send ``msg`` (a pymavlink message) to ``system_id`` (all known if None)."""
        if self._write is None:
            raise LinkError(f"link {self.url} is not open")
        if self._signer is not None:
            self._signer.stamp(self._verifier._timestamp if self._verifier is not None else 0)
        data = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256  # pymavlink's pack() leaves the sequence to its send()
        addr = None
        if system_id is not None and self.endpoint.kind == "udpin":
            addr = self.system(system_id).address
            if addr is None:
                return  # never heard from it: nowhere to send
        self._write(data, addr)
        self.packets_out += 1

    async def wait_for(self, system_id: int, predicate: Callable[[SystemState], bool], timeout_s: float) -> bool:
        """Wait until ``predicate(state)`` holds (checked on every message from the system) or
        ``timeout_s`` mission seconds pass; returns whether it held."""
        s = self.system(system_id)
        if predicate(s):
            return True
        deadline = self.clock.now() + timeout_s
        while True:
            left = deadline - self.clock.now()
            if left <= 0:
                return predicate(s)
            s.changed.clear()
            try:
                async with self.clock.fail_after(left):
                    await s.changed.wait()
            except TimeoutError:
                return predicate(s)
            if predicate(s):
                return True

    async def command(self, system_id: int, command: int, params: tuple[float, ...] = (), *, component: int = 1,
                      timeout_s: float = 1.5, retries: int = 5, use_int: bool = False, frame: int = 0,
                      x: int = 0, y: int = 0, give_up: Callable[[], bool] | None = None,
                      first_confirmation: int = 0, in_progress_timeout_s: float = IN_PROGRESS_TIMEOUT_S) -> Any:
        """Send a command (COMMAND_LONG, or COMMAND_INT with ``use_int``) and wait for its
        COMMAND_ACK, resending on timeout (COMMAND_LONG resends count up ``confirmation``
        from ``first_confirmation``, at most 255: a caller that tries again after a first
        round of resends goes on counting, so the autopilot still knows it is a resend).
        Returns the final ACK, or ``None`` if none came after all retries or once ``give_up()``
        is true (checked before each resend, and while a command in progress is waited for).

        Commands the autopilot executes over time (PX4's DO_GRIPPER: IN_PROGRESS at once,
        ACCEPTED once the gripper's timeout has run, ``payload_deliverer.cpp``): an IN_PROGRESS
        answer stops the resends, and the next answer that is neither IN_PROGRESS nor
        TEMPORARILY_REJECTED is the result, awaited up to ``in_progress_timeout_s`` mission
        seconds (``None`` after that). A TEMPORARILY_REJECTED then is the answer to a
        duplicate (PX4 rejects a second copy of a gripper command in progress), never the
        result. A TEMPORARILY_REJECTED to a resent command may be that too (the first copy's
        IN_PROGRESS was lost): a final answer is awaited for up to :data:`DUPLICATE_WAIT_S`
        before the rejection is taken as the result."""
        s = self.system(system_id)
        p = tuple(params) + (0.0,) * (7 - len(params))
        in_progress, rejected = mavlink2.MAV_RESULT_IN_PROGRESS, mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
        for attempt in range(retries + 1):
            if attempt and give_up is not None and give_up():
                return None
            s.acks.pop(command, None)
            msg: mavlink2.MAVLink_message
            resent = first_confirmation + attempt > 0
            if use_int:
                msg = self.mav.command_int_encode(system_id, component, frame, command, 0, 0,
                                                  p[0], p[1], p[2], p[3], x, y, p[6])
            else:
                msg = self.mav.command_long_encode(system_id, component, command,
                                                   min(255, first_confirmation + attempt), *p)
            self.send(msg, system_id)
            if not await self.wait_for(system_id, lambda st: command in st.acks, timeout_s):
                continue
            ack = s.acks[command]
            if ack.result == in_progress:
                return await self._final_ack(s, command, in_progress_timeout_s, timeout_s, give_up)
            if ack.result == rejected and resent:
                final = await self._final_ack(s, command, DUPLICATE_WAIT_S, timeout_s, give_up, after=ack)
                return final if final is not None else ack
            return ack
        return None

    async def _final_ack(self, s: SystemState, command: int, wait_s: float, step_s: float,
                         give_up: Callable[[], bool] | None, after: Any = None) -> Any:
        """The answer that ends a command in progress: the next COMMAND_ACK of ``command``
        after ``after`` (the latest) that is neither IN_PROGRESS nor TEMPORARILY_REJECTED,
        within ``wait_s`` mission seconds (checking ``give_up()`` every ``step_s``); ``None``
        if none came."""
        skip = (mavlink2.MAV_RESULT_IN_PROGRESS, mavlink2.MAV_RESULT_TEMPORARILY_REJECTED)
        seen = after if after is not None else s.acks.get(command)

        def final(st: SystemState) -> bool:
            a = st.acks.get(command)
            return a is not None and a is not seen and a.result not in skip

        deadline = self.clock.now() + wait_s
        while True:
            left = deadline - self.clock.now()
            if await self.wait_for(s.system_id, final, max(0.0, min(left, step_s))):
                return s.acks[command]
            if left <= 0 or (give_up is not None and give_up()):
                return None

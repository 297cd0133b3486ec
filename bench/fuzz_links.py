"""Packet fuzzing of skymason's two MAVLink ends: prints its figures, asserts nothing, ends by itself.

    .venv/bin/python bench/fuzz_links.py                  # ~1.1 million packets, about a minute or two
    .venv/bin/python bench/fuzz_links.py --packets 200000 --seed 3

What is fed:

- random bytes (1..280 of them), and valid packets cut short;
- packets with a valid CRC of *every* message id of the common dialect, their fields random
  by type with extremes (NaN, +-inf, +-3.4e38, integer limits), addressed to the vehicle;
- the same with random payload bytes under a correct CRC (MAVLink 1 and 2);
- COMMAND_LONG / COMMAND_INT of every command the mock knows, and random ones, with extreme
  parameters; PARAM_SET, SET_MESSAGE_INTERVAL, SET_POSITION_TARGET_*, mission uploads with
  extreme values;
- valid packets mutated (a flipped byte, with and without the CRC mended), packets with a
  random signature, several packets in one datagram.

Into: a mock vehicle, sans-IO (``MockVehicle.receive_bytes`` and ``tick``; one in eight
packets to a vehicle with signing on; vehicles renewed every 25,000 packets, a
:class:`~skymason.mock_autopilot.testing.VehicleHarness` then checks that the vehicle still answers a
command), the pymavlink link's parser (``MavlinkLink._feed``; one in four to a signing link),
and over real loopback UDP (127.0.0.1) into a running :class:`~skymason.mock_autopilot.MockFleet`
vehicle and into a listening ``MavlinkLink``, while a legitimate link flies on: afterwards
both still talk to each other (the vehicle did not re-target, nothing stopped).

Figures: packets and packets per second per target, exceptions that escaped (should be 0),
malformed input the code survived on purpose (counted by the mock), and the process's RSS
(current and maximum) before, during and after (memory should stay flat). The link keeps the
latest message of each type of each system it hears: an unsigned link fed random system ids
fills that up to its bound (255 systems x 64 types, ``vehicles/mavlink_link.py``) and no
further; ``rss_mib_at`` shows (packets, RSS MiB, messages kept) along the way.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import random
import resource
import struct
import sys
import time
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pymavlink.dialects.v20 import common as M  # noqa: E402
from pymavlink.generator.mavcrc import x25crc  # noqa: E402

from skymason.mock_autopilot.site import Site, SiteSlot  # noqa: E402
from skymason.mock_autopilot.testing import VehicleHarness  # noqa: E402
from skymason.mock_autopilot.vehicle import MockVehicle, VehicleConfig  # noqa: E402
from skymason.vehicles.signing import signing_timestamp  # noqa: E402

__all__ = ["PacketFactory", "fuzz_mock", "fuzz_link", "fuzz_udp", "rss_kb", "max_rss_kb", "main"]

KEY = bytes(range(32))  # the fuzzer's own signing key (a test key, nothing secret)
SYSID = 1
_EXTREME_FLOATS = (math.nan, math.inf, -math.inf, 3.4e38, -3.4e38, 1e30, -1e30, 5000.0, -5000.0, 0.0, -0.0,
                   1e-45, 21196.0, 1.0, -1.0, 2.0)
_INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1), "uint8_t": (0, 2**8 - 1), "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1), "int32_t": (-(2**31), 2**31 - 1), "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1), "uint64_t": (0, 2**64 - 1), "uint8_t_mavlink_version": (0, 255),
}
_COMMANDS = (
    M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_DO_REPOSITION, M.MAV_CMD_MISSION_START, M.MAV_CMD_DO_SET_MISSION_CURRENT,
    M.MAV_CMD_DO_PAUSE_CONTINUE, M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_DO_GRIPPER, M.MAV_CMD_REQUEST_MESSAGE,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, M.MAV_CMD_GET_HOME_POSITION, M.MAV_CMD_DO_SET_HOME,
    M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_INJECT_FAILURE,
)
_SITE = Site([SiteSlot(10, 0.0, 0.0, -0.1), SiteSlot(11, 0.0, 1.0, -0.1)], (-8.0, 2.0, 0.0))


def rss_kb() -> int:
    """The process's resident set size now, KiB."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") // 1024
    except OSError:
        return 0


def max_rss_kb() -> int:
    """The process's maximum resident set size so far, KiB."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


class PacketFactory:
    """Random, truncated, mutated and valid-CRC MAVLink packets (see the module docstring)."""

    def __init__(self, seed: int = 0, target_system: int = SYSID):
        self.rng = random.Random(seed)
        self.target = target_system
        self.enc = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.signer = M.MAVLink(None, srcSystem=254, srcComponent=190)
        self.signer.signing.secret_key = KEY
        self.signer.signing.sign_outgoing = True
        self.signer.signing.timestamp = signing_timestamp(time.time())  # current: its packets pass the checks
        self.classes = sorted(M.mavlink_map.items())
        self._next_id = 0
        self.kinds = (
            (self.random_bytes, 10), (self.truncated, 8), (self.every_message, 25), (self.raw_payload, 12),
            (self.command, 20), (self.special, 10), (self.mutated, 8), (self.bad_signature, 4), (self.several, 3),
        )
        self._table = [f for f, w in self.kinds for _ in range(w)]

    def next(self) -> bytes:
        return self.rng.choice(self._table)()

    # -- values ---------------------------------------------------------------------------
    def _value(self, ftype: str) -> object:
        r = self.rng
        if ftype in ("float", "double"):
            return r.choice(_EXTREME_FLOATS) if r.random() < 0.6 else r.uniform(-1e6, 1e6)
        if ftype == "char":
            return bytes(r.randrange(1, 256) for _ in range(r.randrange(0, 17)))
        lo, hi = _INT_RANGES.get(ftype, (0, 255))
        return r.choice((lo, hi, 0, 1, r.randint(lo, hi)))

    def _fields(self, cls: type) -> list:
        out = []
        lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))  # array_lengths is in wire order
        for name, ftype in zip(cls.fieldnames, cls.fieldtypes):
            n = lengths.get(name, 0)
            if name == "target_system":
                v = self.rng.choice((self.target, self.target, 0, self.rng.randrange(256)))
            elif name == "target_component":
                v = self.rng.choice((1, 1, 0, self.rng.randrange(256)))
            elif ftype == "char":
                v = self._value("char")[: n or 16]
            elif n:
                v = [self._value(ftype) for _ in range(n)]
            else:
                v = self._value(ftype)
            out.append(v)
        return out

    def _pack(self, msg: object, *, signed: bool = False) -> bytes:
        mav = self.signer if signed else self.enc
        try:
            buf = msg.pack(mav)
        except Exception:  # a value this pymavlink cannot encode (e.g. a float beyond float32)
            return b""
        mav.seq = (mav.seq + 1) & 0xFF
        return buf

    # -- packet kinds ---------------------------------------------------------------------
    def random_bytes(self) -> bytes:
        r = self.rng
        head = r.choice((b"", b"\xfd", b"\xfe"))
        return head + bytes(r.randrange(256) for _ in range(r.randrange(1, 280)))

    def truncated(self) -> bytes:
        p = self.every_message() or self.command()
        return p[: self.rng.randrange(0, max(1, len(p)))]

    def every_message(self) -> bytes:
        """A valid packet of the next message id (round robin over the dialect), random fields."""
        msg_id, cls = self.classes[self._next_id % len(self.classes)]
        self._next_id += 1
        try:
            msg = cls(*self._fields(cls))
        except Exception:
            return b""
        return self._pack(msg, signed=self.rng.random() < 0.1)

    def raw_payload(self) -> bytes:
        """Random payload bytes under a correct header and CRC (MAVLink 2, or 1 for ids < 256)."""
        r = self.rng
        msg_id, cls = r.choice(self.classes)
        size = cls.unpacker.size
        payload = bytes(r.randrange(256) for _ in range(r.randrange(0, size + 1)))
        if msg_id < 256 and r.random() < 0.2:
            hdr = struct.pack("<BBBBBB", 0xFE, len(payload), r.randrange(256), r.randrange(1, 256), r.randrange(256), msg_id)
        else:
            hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, r.randrange(256), r.randrange(1, 256),
                              r.randrange(256), msg_id & 0xFFFF, msg_id >> 16)
        crc = x25crc(hdr[1:] + payload)
        crc.accumulate(struct.pack("B", cls.crc_extra))
        return hdr + payload + struct.pack("<H", crc.crc)

    def command(self) -> bytes:
        r = self.rng
        cmd = r.choice(_COMMANDS) if r.random() < 0.85 else r.randrange(65536)
        p = [r.choice(_EXTREME_FLOATS) if r.random() < 0.5 else r.uniform(-100, 100) for _ in range(7)]
        if r.random() < 0.5:
            msg = self.enc.command_long_encode(self.target, 1, cmd, r.randrange(256), *p)
        else:
            x, y = (r.choice((0, 2**31 - 1, -(2**31), r.randrange(-(2**31), 2**31))) for _ in range(2))
            msg = self.enc.command_int_encode(self.target, 1, r.randrange(20), cmd, 0, 0, p[0], p[1], p[2], p[3], x, y, p[6])
        return self._pack(msg, signed=r.random() < 0.1)

    def special(self) -> bytes:
        r = self.rng
        f = lambda: r.choice(_EXTREME_FLOATS)  # noqa: E731
        e, t = self.enc, self.target
        k = r.randrange(6)
        if k == 0:
            name = r.choice((b"MPC_XY_CRUISE", b"MIS_TAKEOFF_ALT", b"SYS_FAILURE_EN", b"NAV_ACC_RAD", b"WPNAV_SPEED",
                             b"RTL_RETURN_ALT", b"COM_DISARM_LAND", b"MPC_Z_VEL_MAX_UP"))
            msg = e.param_set_encode(t, 1, name, f(), r.choice((6, 9, 4, 2)))
        elif k == 1:
            msg = e.set_position_target_local_ned_encode(0, t, 1, r.choice((1, 7, 8, 9, 12, 0)), r.randrange(65536),
                                                         f(), f(), f(), f(), f(), f(), f(), f(), f(), f(), f())
        elif k == 2:
            msg = e.set_position_target_global_int_encode(0, t, 1, r.choice((5, 6, 11, 0)), r.randrange(65536),
                                                          r.randrange(-(2**31), 2**31), r.randrange(-(2**31), 2**31),
                                                          f(), f(), f(), f(), f(), f(), f(), f(), f())
        elif k == 3:
            msg = e.mission_count_encode(t, 1, r.choice((0, 1, 3, 65535)), r.choice((0, 1, 2, 255, 7)))
        elif k == 4:
            msg = e.mission_item_int_encode(t, 1, r.randrange(4), r.choice((0, 3, 6, 1)), r.choice((16, 22, 21, 20, 178, 211)),
                                            0, 1, f(), f(), f(), f(), r.randrange(-(2**31), 2**31),
                                            r.randrange(-(2**31), 2**31), f(), 0)
        else:
            msg = e.command_long_encode(t, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, r.choice((33, 0, 30, 2**24)), f(), 0, 0, 0, 0, 0)
        return self._pack(msg)

    def mutated(self) -> bytes:
        r = self.rng
        p = bytearray(self.every_message() or self.command())
        if not p:
            return b""
        for _ in range(r.randrange(1, 4)):
            p[r.randrange(len(p))] = r.randrange(256)
        if r.random() < 0.5 and len(p) > 12 and p[0] == 0xFD and p[1] + 12 <= len(p):
            # mend the CRC over the mutated bytes (a well-formed packet with odd contents)
            cls = M.mavlink_map.get(p[7] | p[8] << 8 | p[9] << 16)
            if cls is not None:
                end = 10 + p[1]
                crc = x25crc(bytes(p[1:end]))
                crc.accumulate(struct.pack("B", cls.crc_extra))
                p[end:end + 2] = struct.pack("<H", crc.crc)
        return bytes(p)

    def bad_signature(self) -> bytes:
        p = self.every_message()
        if not p or p[0] != 0xFD:
            return p
        p = bytearray(p)
        if not p[2] & 1:
            return bytes(p) + bytes(self.rng.randrange(256) for _ in range(13))
        p[-1] ^= 0x5A
        return bytes(p)

    def several(self) -> bytes:
        return b"".join(self.next() for _ in range(self.rng.randrange(2, 6)))


# -- targets ----------------------------------------------------------------------------------
def _new_vehicle(rng: random.Random, signing: bool) -> MockVehicle:
    cfg = VehicleConfig(SYSID, autopilot=rng.choice(("px4", "ardupilot")), spawn=(-5.0, 0.0, 0.0),
                        signing_key=KEY if signing else None, allow_fault_injection=rng.random() < 0.5)
    return MockVehicle(cfg, _SITE, now_s=0.0)


def _still_answers(v: MockVehicle, now: float) -> bool:
    """A vehicle that was not told to go silent still sends telemetry and ACKs a command."""
    if v.crashed or v._link_off:
        return True  # told to (an authorised INJECT_FAILURE): fine
    h = VehicleHarness(v, now_s=now + 1.0)
    if v.signing:
        h.gcs.signing.secret_key = KEY
        h.gcs.signing.sign_outgoing = True
        h.gcs.signing.link_id = 7
        h.gcs.signing.timestamp = signing_timestamp(time.time())
    telemetry = h.run(2.0)
    return bool(telemetry) and h.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HEARTBEAT) is not None


def fuzz_mock(n: int, seed: int = 0, *, renew_every: int = 25_000, signed_share: float = 0.125) -> dict:
    """Feed ``n`` packets into sans-IO mock vehicles; returns the figures."""
    rng = random.Random(seed)
    pf = PacketFactory(seed)
    plain, signed = _new_vehicle(rng, False), _new_vehicle(rng, True)
    now = 0.0
    stats = {"packets": 0, "exceptions": 0, "vehicles": 2, "not_answering": 0, "survived": {}, "first_error": None}
    t0 = time.perf_counter()

    def retire(v: MockVehicle) -> None:
        for k, c in v.errors.items():
            stats["survived"][k] = stats["survived"].get(k, 0) + c
        if not _still_answers(v, now):
            stats["not_answering"] += 1

    for i in range(n):
        pkt = pf.next()
        v = signed if rng.random() < signed_share else plain
        try:
            v.receive_bytes(pkt, now, from_link=rng.random() < 0.5)
            if i % 16 == 0:
                now += 0.05
                v.tick(now)
        except Exception:
            stats["exceptions"] += 1
            if stats["first_error"] is None:
                stats["first_error"] = traceback.format_exc()
        stats["packets"] += 1
        if (i + 1) % renew_every == 0:
            retire(plain)
            retire(signed)
            plain, signed = _new_vehicle(rng, False), _new_vehicle(rng, True)
            stats["vehicles"] += 2
            now = 0.0
    retire(plain)
    retire(signed)
    stats["seconds"] = time.perf_counter() - t0
    return stats


async def _fuzz_link(n: int, seed: int, signed_share: float) -> dict:
    from skymason.vehicles.clock import Clock
    from skymason.vehicles.mavlink_link import MavlinkLink

    pf = PacketFactory(seed + 1, target_system=255)
    rng = random.Random(seed + 2)
    clock = Clock()
    plain = MavlinkLink("udpin:127.0.0.1:0", clock)
    signed = MavlinkLink("udpin:127.0.0.1:0", clock, signing_key=KEY)
    stats = {"packets": 0, "exceptions": 0, "first_error": None}
    t0 = time.perf_counter()
    for i in range(n):
        pkt = pf.next()
        link = signed if rng.random() < signed_share else plain
        try:
            link._feed(pkt, ("127.0.0.1", 20000 + rng.randrange(8)))
        except Exception:
            stats["exceptions"] += 1
            if stats["first_error"] is None:
                stats["first_error"] = traceback.format_exc()
        stats["packets"] += 1
        if i % 2000 == 0:
            await asyncio.sleep(0)
        if (i + 1) % max(1, n // 5) == 0:
            kept = sum(len(x.messages) for x in plain.systems.values())
            stats.setdefault("rss_mib_at", []).append((i + 1, rss_kb() // 1024, kept))
    stats["seconds"] = time.perf_counter() - t0
    stats["systems"] = len(plain.systems)
    stats["signed_link_accepted"] = (signed.signing_stats or {}).get("ok", 0)
    stats["signed_link_rejected"] = sum(c for k, c in (signed.signing_stats or {}).items() if k != "ok")
    return stats


def fuzz_link(n: int, seed: int = 0, *, signed_share: float = 0.25) -> dict:
    """Feed ``n`` packets into ``MavlinkLink._feed`` (a plain and a signing link); returns the figures."""
    return asyncio.run(_fuzz_link(n, seed, signed_share))


async def _fuzz_udp(n: int, seed: int) -> dict:
    import socket

    from skymason.mock_autopilot.fleet import MockFleet
    from skymason.vehicles.clock import Clock
    from skymason.vehicles.mavlink_link import MavlinkLink

    pf = PacketFactory(seed + 3)
    stats: dict = {"packets": 0, "exceptions": 0}
    async with MockFleet(1, speedup=10.0, site=_SITE) as fleet:
        ep = fleet.endpoints[0]
        remote_before = ep.remote
        link = await MavlinkLink(fleet.connection_strings[0], Clock(10.0)).open()
        to_vehicle, to_link = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
        for sock in (to_vehicle, to_link):
            sock.bind(("127.0.0.1", 0))
            sock.setblocking(False)
        try:
            if not await link.wait_for(SYSID, lambda s: s.heartbeat is not None, 10.0):
                stats["exceptions"] += 1
            link_addr = ("127.0.0.1", link._transport.get_extra_info("sockname")[1])
            vehicle_addr = fleet.vehicle_addresses[0]
            in0, link0 = ep.datagrams_in, link.packets_in + link.bad_packets
            t0 = time.perf_counter()
            sent = 0
            for i in range(n):
                sock, addr = (to_vehicle, vehicle_addr) if i % 2 == 0 else (to_link, link_addr)
                try:
                    sock.sendto(pf.next() or b"\x00", addr)
                    sent += 1
                except (BlockingIOError, OSError):
                    await asyncio.sleep(0.001)
                if i % 2:
                    await asyncio.sleep(0)  # let the receivers read (one datagram per socket per loop turn)
            stats["seconds"] = time.perf_counter() - t0
            stats["packets"] = sent
            await asyncio.sleep(0.3)
            heard = link.system(SYSID).arrivals
            await asyncio.sleep(1.0)
            ack = await link.command(SYSID, M.MAV_CMD_REQUEST_MESSAGE, (M.MAVLINK_MSG_ID_HEARTBEAT,), timeout_s=1.0)
            stats["vehicle_got"] = ep.datagrams_in - in0
            stats["link_got_packets"] = link.packets_in + link.bad_packets - link0
            stats["vehicle_remote_unchanged"] = ep.remote == remote_before
            stats["link_address_of_vehicle_unchanged"] = link.system(SYSID).address == vehicle_addr
            stats["telemetry_after"] = link.system(SYSID).arrivals - heard
            stats["command_after"] = ack is not None
            stats["tick_errors"] = ep.tick_errors
            stats["vehicle_sent_to_stray"] = _drain(to_vehicle)
        finally:
            to_vehicle.close()
            to_link.close()
            await link.close()
    return stats


def _drain(sock: object) -> int:
    got = 0
    while True:
        try:
            sock.recv(65536)
            got += 1
        except (BlockingIOError, OSError):
            return got


def fuzz_udp(n: int, seed: int = 0) -> dict:
    """Send ``n`` datagrams over loopback UDP, half to a mock vehicle, half to a listening link,
    while the link and the vehicle talk; returns the figures."""
    return asyncio.run(_fuzz_udp(n, seed))


def _report(name: str, st: dict, rss0: int) -> None:
    rate = st["packets"] / st["seconds"] if st.get("seconds") else 0.0
    extra = {k: v for k, v in st.items() if k not in ("packets", "seconds", "exceptions", "first_error")}
    print(f"{name:<28} {st['packets']:>9,} packets  {rate:>9,.0f} /s  exceptions {st['exceptions']}  "
          f"RSS {rss0 // 1024} -> {rss_kb() // 1024} MiB (max {max_rss_kb() // 1024} MiB)  {extra}", flush=True)
    if st.get("first_error"):
        print(st["first_error"], flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--packets", type=int, default=1_100_000, help="total packets (default 1,100,000)")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    total = max(1000, a.packets)
    n_mock, n_link = int(total * 0.45), int(total * 0.45)
    n_udp = total - n_mock - n_link
    print(f"fuzz_links: {total:,} packets (seed {a.seed}); start RSS {rss_kb() // 1024} MiB, "
          f"max {max_rss_kb() // 1024} MiB", flush=True)
    grand = {"packets": 0, "exceptions": 0}
    t0 = time.perf_counter()
    half = n_mock // 2
    for name, fn in (("mock sans-IO (1st half)", lambda: fuzz_mock(half, a.seed)),
                     ("mock sans-IO (2nd half)", lambda: fuzz_mock(n_mock - half, a.seed + 100)),
                     ("MavlinkLink._feed", lambda: fuzz_link(n_link, a.seed)),
                     ("loopback UDP (mock + link)", lambda: fuzz_udp(n_udp, a.seed))):
        rss0 = rss_kb()
        st = fn()
        _report(name, st, rss0)
        grand["packets"] += st["packets"]
        grand["exceptions"] += st["exceptions"]
    secs = time.perf_counter() - t0
    print(f"total {grand['packets']:,} packets in {secs:.1f} s ({grand['packets'] / secs:,.0f} /s), "
          f"exceptions {grand['exceptions']}, end RSS {rss_kb() // 1024} MiB, max {max_rss_kb() // 1024} MiB", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

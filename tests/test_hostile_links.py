"""Hostile links: stray datagrams, watchers, signing, fault-injection rights, runaway values,
lost ACKs and packet fuzzing, against the mock autopilot and the pymavlink link (127.0.0.1 only)."""

from __future__ import annotations

import asyncio
import hashlib
import importlib.util
import logging
import math
import os
import socket
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M

from skymason.mission.config import ConfigError, MissionConfig
from skymason.mission.events import EventLog
from skymason.mission.mavlink_backend import fly
from skymason.mock_autopilot.errors import ConfigError as MockConfigError
from skymason.mock_autopilot.fleet import MockFleet
from skymason.mock_autopilot.site import Site, SiteSlot
from skymason.mock_autopilot.testing import MavlinkClient, VehicleHarness
from skymason.mock_autopilot.udp import free_udp_ports
from skymason.mock_autopilot.vehicle import MockVehicle, VehicleConfig
from skymason.vehicles.clock import Clock
from skymason.vehicles.geo import DEFAULT_HOME, ned_to_global
from skymason.vehicles.mavlink import MavlinkVehicle
from skymason.vehicles.mavlink_link import LinkError, MavlinkLink
from skymason.vehicles.signing import SignatureVerifier, SigningKeyError, parse_signing_key, signing_timestamp
from tests.helpers import mission_fleet

SPEEDUP = 20.0
SITE = Site([SiteSlot(10, 0.0, 0.0, -0.1), SiteSlot(11, 0.0, 1.0, -0.1)], (-8.0, 2.0, 0.0))
PASSPHRASE = "hostile links are everywhere"
KEY = hashlib.sha256(PASSPHRASE.encode()).digest()


def _stray() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s


def _drain(sock: socket.socket) -> int:
    n = 0
    while True:
        try:
            sock.recv(65536)
            n += 1
        except (BlockingIOError, OSError):
            return n


def _signed_encoder(key: bytes, sysid: int = 255, link_id: int = 0) -> M.MAVLink:
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=190)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = signing_timestamp(time.time())
    return mav


def _pack(mav: M.MAVLink, msg) -> bytes:
    buf = msg.pack(mav)
    mav.seq = (mav.seq + 1) & 0xFF
    return buf


async def _heard(link: MavlinkLink, sysid: int, wall_s: float) -> int:
    """Messages the link hears from ``sysid`` in ``wall_s`` wall seconds."""
    before = link.system(sysid).arrivals
    await asyncio.sleep(wall_s)
    return link.system(sysid).arrivals - before


# -- 1. addressing ---------------------------------------------------------------------------------
@pytest.mark.asyncio
async def test_one_byte_datagram_does_not_take_the_vehicle():
    """The tester's attack: one byte to the vehicle's port from any port. The mock answers its
    configured client address only, so the mission's link keeps its telemetry."""
    async with MockFleet(1, speedup=SPEEDUP, site=SITE) as fleet:
        async with MavlinkLink(fleet.connection_strings[0], Clock(SPEEDUP)) as link:
            assert await link.wait_for(1, lambda s: s.heartbeat is not None, 5.0)
            attacker = _stray()
            try:
                attacker.sendto(b"\x00", fleet.vehicle_addresses[0])
                enc = M.MAVLink(None, srcSystem=200, srcComponent=190)  # and a valid packet from elsewhere
                attacker.sendto(_pack(enc, enc.heartbeat_encode(6, 8, 0, 0, 0)), fleet.vehicle_addresses[0])
                await asyncio.sleep(0.2)
                assert await _heard(link, 1, 1.0) > 5  # telemetry still flows to the mission's link
                assert _drain(attacker) == 0  # and nothing went to the attacker
                ep = fleet.endpoints[0]
                assert ep.remote == ep.default_remote and ep.foreign_datagrams == 2
                ack = await link.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, (1,), timeout_s=0.5)
                assert ack is not None and ack.result == 0
            finally:
                attacker.close()


@pytest.mark.asyncio
async def test_a_watching_gcs_does_not_take_the_vehicle():
    """A ground station on the GCS link (and one that sends to the client link) watches; the
    mission's link keeps its telemetry, and a stray datagram to the GCS socket does not divert
    the watcher's either."""
    [gcs_port] = free_udp_ports(1)
    async with MockFleet(1, speedup=SPEEDUP, site=SITE, gcs_port=gcs_port) as fleet:
        gcs = MavlinkClient()
        await gcs.listen("127.0.0.1", gcs_port)
        try:
            async with MavlinkLink(fleet.connection_strings[0], Clock(SPEEDUP)) as link:
                assert await link.wait_for(1, lambda s: s.heartbeat is not None, 5.0)
                await gcs.recv_match("HEARTBEAT", timeout=5)
                # the watcher talks: heartbeats and a request on its own link, and a packet to the client link
                gcs.send(gcs.mav.heartbeat_encode(6, 8, 0, 0, 0), 1)
                ack = await gcs.command_long(1, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
                assert ack.result == 0
                gcs.transport.sendto(_pack(gcs.mav, gcs.mav.heartbeat_encode(6, 8, 0, 0, 0)), fleet.vehicle_addresses[0])
                stray = _stray()
                try:
                    stray.sendto(b"\xfd", fleet.gcs_addresses[0])
                    await asyncio.sleep(0.2)
                    assert await _heard(link, 1, 1.0) > 5
                    n = len(gcs.history)
                    await asyncio.sleep(0.5)
                    assert len(gcs.history) > n  # the watcher still watches
                    assert _drain(stray) == 0
                finally:
                    stray.close()
                ep = fleet.endpoints[0]
                assert ep.remote == ep.default_remote and ep.gcs_remote == ("127.0.0.1", gcs_port)
        finally:
            gcs.close()


@pytest.mark.asyncio
async def test_udpout_client_is_latched_on_its_first_valid_packet_and_kept():
    """No client port configured: the vehicle waits for a client to connect to its port, takes
    the first sender of a *valid* MAVLink packet (not a 1-byte datagram) and keeps it."""
    async with MockFleet(1, speedup=SPEEDUP, site=SITE, client_link="udpout") as fleet:
        assert fleet.connection_strings == [f"udpout:{h}:{p}" for h, p in fleet.vehicle_addresses]
        early = _stray()
        early.sendto(b"\x01", fleet.vehicle_addresses[0])  # garbage first: not latched onto
        await asyncio.sleep(0.1)
        assert fleet.endpoints[0].remote is None
        async with MavlinkLink(fleet.connection_strings[0], Clock(SPEEDUP)) as link:  # sends its GCS heartbeat
            assert await link.wait_for(1, lambda s: s.heartbeat is not None, 5.0)
            late = _stray()
            try:
                enc = M.MAVLink(None, srcSystem=200, srcComponent=190)
                late.sendto(_pack(enc, enc.heartbeat_encode(6, 8, 0, 0, 0)), fleet.vehicle_addresses[0])
                await asyncio.sleep(0.2)
                assert await _heard(link, 1, 1.0) > 5
                assert _drain(late) == 0 and _drain(early) == 0
            finally:
                late.close()
                early.close()


@pytest.mark.asyncio
async def test_link_does_not_follow_a_spoofed_system_id_to_another_address():
    async with MockFleet(1, speedup=SPEEDUP, site=SITE) as fleet:
        async with MavlinkLink(fleet.connection_strings[0], Clock(SPEEDUP)) as link:
            assert await link.wait_for(1, lambda s: s.heartbeat is not None, 5.0)
            real = link.system(1).address
            spoof = _stray()
            try:
                enc = M.MAVLink(None, srcSystem=1, srcComponent=1)  # claims to be UAV 1
                port = link._transport.get_extra_info("sockname")[1]
                spoof.sendto(_pack(enc, enc.heartbeat_encode(2, 12, 0, 0, 0)), ("127.0.0.1", port))
                await asyncio.sleep(0.2)
                assert link.system(1).address == real
                ack = await link.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, (1,), timeout_s=0.5)
                assert ack is not None and fleet.vehicle(1).armed and _drain(spoof) <= 1  # at most a GCS heartbeat
            finally:
                spoof.close()


# -- 2. signing ------------------------------------------------------------------------------------
def test_key_parsing_is_one_format_on_both_sides():
    assert parse_signing_key(PASSPHRASE) == KEY  # MAVProxy's "signing setup PASSPHRASE"
    assert parse_signing_key(KEY.hex()) == KEY == parse_signing_key(KEY.hex().upper()) == parse_signing_key(KEY)
    assert VehicleConfig(1, signing_key=PASSPHRASE).signing_key == KEY
    assert MavlinkLink("udpin:127.0.0.1:0", Clock(), signing_key=KEY.hex()).mav.signing.secret_key == KEY
    with pytest.raises(SigningKeyError):
        parse_signing_key("   ")
    with pytest.raises(MockConfigError):
        VehicleConfig(1, signing_key=b"short")
    with pytest.raises(LinkError):
        MavlinkLink("udpin:127.0.0.1:0", Clock(), signing_key=b"\x01" * 31)


def _signed_vehicle(**kw) -> tuple[VehicleHarness, list[float]]:
    wall = [time.time()]
    v = MockVehicle(VehicleConfig(1, spawn=(-5.0, 0.0, 0.0), signing_key=PASSPHRASE, **kw), SITE,
                    wall_clock=lambda: wall[0])
    h = VehicleHarness(v)
    h.gcs = _signed_encoder(KEY)
    return h, wall


def test_signing_rejects_unsigned_wrong_key_replayed_and_stale_and_accepts_signed():
    h, wall = _signed_vehicle()
    v = h.vehicle
    out = h.run(1.0)
    assert out  # telemetry, all of it signed with the key
    raw = v.tick(h.now + 1.0)
    check = SignatureVerifier(KEY, wall_clock=lambda: wall[0])
    assert raw and all(check.check(m) == "ok" for m in M.MAVLink(None).parse_buffer(b"".join(raw)))
    # unsigned, and signed with a wrong key: dropped and counted, nothing done
    plain = M.MAVLink(None, srcSystem=99, srcComponent=1)
    arm = lambda mav: mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)  # noqa: E731
    assert not [m for m in h.feed(_pack(plain, arm(plain))) if m.get_type() == "COMMAND_ACK"]
    wrong = _signed_encoder(os.urandom(32), sysid=98)
    assert not [m for m in h.feed(_pack(wrong, arm(wrong))) if m.get_type() == "COMMAND_ACK"]
    assert not v.armed
    # signed: accepted
    good = _pack(h.gcs, arm(h.gcs))
    assert [m.result for m in h.feed(good) if m.get_type() == "COMMAND_ACK"] == [0] and v.armed
    # replayed (the very same bytes, or any older timestamp of that stream): dropped
    h.send(h.gcs.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0))
    assert not v.armed
    assert not [m for m in h.feed(good) if m.get_type() == "COMMAND_ACK"] and not v.armed
    # a new stream whose timestamp is over a minute old: stale
    old = _signed_encoder(KEY, sysid=97)
    old.signing.timestamp = signing_timestamp(wall[0] - 120)
    assert not [m for m in h.feed(_pack(old, arm(old))) if m.get_type() == "COMMAND_ACK"] and not v.armed
    st = v.signing_stats
    assert (st["unsigned"], st["bad_signature"], st["replayed"], st["stale"]) == (1, 1, 1, 1) and st["ok"] == 2


def test_inject_failure_needs_an_authorised_source():
    """Signing off: DENIED unless opted in (and then only from a configured link address);
    signing on: only signed packets count at all, and they may."""
    def inject(h: VehicleHarness, from_link: bool = True, sysid: int = 99):
        mav = M.MAVLink(None, srcSystem=sysid, srcComponent=1) if not h.vehicle.signing else h.gcs
        data = _pack(mav, mav.command_long_encode(1, 1, M.MAV_CMD_INJECT_FAILURE, 0, M.FAILURE_UNIT_SYSTEM_MOTOR,
                                                  M.FAILURE_TYPE_OFF, 0, 0, 0, 0, 0))
        msgs = [m for m in _decode(h.vehicle.receive_bytes(data, h.now, from_link=from_link)) if m.get_type() == "COMMAND_ACK"]
        return msgs[0].result if msgs else None

    for opt_in in (False, True):
        v = MockVehicle(VehicleConfig(1, spawn=(-5.0, 0.0, 0.0), allow_fault_injection=opt_in), SITE)
        h = VehicleHarness(v)
        h.run(1.0)
        h.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert inject(h, from_link=False) == M.MAV_RESULT_DENIED and not v.crashed  # a stranger: never
        assert inject(h, from_link=True) == (M.MAV_RESULT_ACCEPTED if opt_in else M.MAV_RESULT_DENIED)
        assert v.crashed == opt_in
        assert v.refused["INJECT_FAILURE"] == (1 if opt_in else 2)
    h, _ = _signed_vehicle()
    h.run(1.0)
    plain = M.MAVLink(None, srcSystem=99, srcComponent=1)
    unsigned = _pack(plain, plain.command_long_encode(1, 1, M.MAV_CMD_INJECT_FAILURE, 0, M.FAILURE_UNIT_SYSTEM_MOTOR,
                                                      M.FAILURE_TYPE_OFF, 0, 0, 0, 0, 0))
    assert h.vehicle.receive_bytes(unsigned, h.now) == [] or not h.vehicle.crashed
    assert not h.vehicle.crashed and h.vehicle.signing_stats["unsigned"] >= 1
    assert inject(h, from_link=False) == M.MAV_RESULT_ACCEPTED and h.vehicle.crashed  # signed: from anywhere


def _decode(datagrams):
    from skymason.mock_autopilot.testing import decode_datagrams

    p = M.MAVLink(None)
    p.robust_parsing = True
    return decode_datagrams(p, datagrams)


@pytest.mark.asyncio
async def test_unsigned_inject_failure_from_system_99_is_denied_over_udp():
    """The tester's crash: an unsigned INJECT_FAILURE (motor off) from system 99, on the
    vehicle's own link and from a stray port. Denied both ways; PARAM_SET from the stray
    port is refused too (the value stays), from the link it is taken."""
    async with MockFleet(1, speedup=SPEEDUP, site=SITE) as fleet:
        c = MavlinkClient(system_id=99, component_id=1)
        await c.listen("127.0.0.1", fleet.client_ports[0])
        stray = _stray()
        try:
            await c.recv_match("HEARTBEAT", timeout=5)
            assert (await c.command_long(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)).result == 0
            ack = await c.command_long(1, M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SYSTEM_MOTOR, M.FAILURE_TYPE_OFF)
            assert ack.result == M.MAV_RESULT_DENIED and not fleet.vehicle(1).crashed
            fut = asyncio.ensure_future(c.recv_match("COMMAND_ACK", condition=lambda m: m.command == M.MAV_CMD_INJECT_FAILURE))
            await asyncio.sleep(0)
            stray.sendto(_pack(c.mav, c.mav.command_long_encode(1, 1, M.MAV_CMD_INJECT_FAILURE, 0, M.FAILURE_UNIT_SYSTEM_MOTOR,
                                                                M.FAILURE_TYPE_OFF, 0, 0, 0, 0, 0)), fleet.vehicle_addresses[0])
            assert (await fut).result == M.MAV_RESULT_DENIED and not fleet.vehicle(1).crashed
            assert fleet.refused(1)["INJECT_FAILURE"] == 2
            stray.sendto(_pack(c.mav, c.mav.param_set_encode(1, 1, b"MPC_XY_CRUISE", 99.0, M.MAV_PARAM_TYPE_REAL32)),
                         fleet.vehicle_addresses[0])
            await asyncio.sleep(0.2)
            assert fleet.vehicle(1).params.get("MPC_XY_CRUISE") == 2.0 and fleet.refused(1)["PARAM_SET"] == 1
            c.send(c.mav.param_set_encode(1, 1, b"MPC_XY_CRUISE", 3.0, M.MAV_PARAM_TYPE_REAL32), 1)
            await c.recv_match("PARAM_VALUE", condition=lambda m: m.param_value == 3.0, timeout=5)
        finally:
            stray.close()
            c.close()


# -- 3. runaway values -------------------------------------------------------------------------------
@pytest.mark.asyncio
async def test_change_speed_5000_is_clamped_and_telemetry_keeps_flowing():
    async with MockFleet(1, speedup=SPEEDUP, site=SITE) as fleet:
        c = MavlinkClient()
        await c.listen("127.0.0.1", fleet.client_ports[0])
        try:
            await c.recv_match("HEARTBEAT", timeout=5)
            assert (await c.command_long(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)).result == 0
            assert (await c.command_long(1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)).result == 0
            assert (await c.command_long(1, M.MAV_CMD_DO_CHANGE_SPEED, 1, 5000, -1)).result == 0
            for bad in (math.nan, math.inf):
                assert (await c.command_long(1, M.MAV_CMD_DO_CHANGE_SPEED, 1, bad, -1)).result == M.MAV_RESULT_DENIED
            g = ned_to_global(DEFAULT_HOME, (2000.0, 0.0, -3.0))  # 2 km away at 5000 m/s
            c.send(c.mav.command_int_encode(1, 1, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_DO_REPOSITION, 0, 0, 5000, 1, 0, math.nan,
                                            round(g.lat_deg * 1e7), round(g.lon_deg * 1e7), g.alt_m), 1)
            ack = await c.recv_match("COMMAND_ACK", condition=lambda m: m.command == M.MAV_CMD_DO_REPOSITION, timeout=5)
            assert ack.result == 0
            await asyncio.sleep(0.3)
            n = sum(1 for m in c.history if m.get_type() == "GLOBAL_POSITION_INT")
            await asyncio.sleep(1.0)
            gpi = [m for m in c.history if m.get_type() == "GLOBAL_POSITION_INT"]
            assert len(gpi) - n > 20  # telemetry flows (the timer survived)
            assert max(math.hypot(m.vx, m.vy) for m in gpi[n:]) <= 1200 + 1  # cm/s: the vehicle's 12 m/s
            v, ep = fleet.vehicle(1), fleet.endpoints[0]
            assert v.kin.h_speed == 12.0 and ep.tick_errors == 0 and v.errors["encode"] == 0
            # an altitude far beyond the vehicle's ceiling is clamped to it
            assert (await c.command_long(1, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 1e9)).result == 0
            assert -v.kin.td <= v.config.max_altitude_m
        finally:
            c.close()


def test_telemetry_encoders_clamp_and_never_raise():
    v = MockVehicle(VehicleConfig(1), SITE)
    h = VehicleHarness(v)
    h.run(1.0)
    v.kin.vn, v.kin.ve = 1e9, -1e9  # a runaway state (no command can produce one any more)
    v._build_gpi()
    v._build_vfr()
    out = _decode(v._flush(h.now))
    [gpi] = [m for m in out if m.get_type() == "GLOBAL_POSITION_INT"]
    assert (gpi.vx, gpi.vy) == (32767, -32768) and v.errors["encode"] == 1
    assert [m for m in out if m.get_type() == "VFR_HUD"]  # float fields took 1.4e9 as they are
    assert h.run(1.0)  # and the streams go on


@pytest.mark.asyncio
async def test_an_exception_in_one_tick_does_not_stop_the_timer():
    async with MockFleet(1, speedup=SPEEDUP, site=SITE) as fleet:
        c = MavlinkClient()
        await c.listen("127.0.0.1", fleet.client_ports[0])
        try:
            await c.recv_match("HEARTBEAT", timeout=5)
            v = fleet.vehicle(1)
            real, calls = v.tick, [0]

            def tick(now_s):
                calls[0] += 1
                if calls[0] == 1:
                    raise RuntimeError("a bug in one tick")
                return real(now_s)

            v.tick = tick
            await asyncio.sleep(0.2)
            n = len(c.history)
            await asyncio.sleep(0.5)
            assert len(c.history) > n + 5 and fleet.endpoints[0].tick_errors == 1
        finally:
            c.close()


# -- 4. lost ACKs ------------------------------------------------------------------------------------
def test_a_resent_release_is_answered_from_the_cache_even_after_other_commands():
    site = Site([SiteSlot(10, 0.0, 0.0, -0.1)], (-8.0, 2.0, 0.0))
    v = MockVehicle(VehicleConfig(1, spawn=(-5.0, 0.0, 0.0)), site)
    h = VehicleHarness(v)
    h.run(1.0)
    assert h.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert h.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan).result == 0
    h.run(5.0)

    def goto(n, e, d):
        g = ned_to_global(DEFAULT_HOME, (n, e, d))
        assert h.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_INT, -1, 1, 0, math.nan,
                             round(g.lat_deg * 1e7), round(g.lon_deg * 1e7), g.alt_m).result == 0
        assert h.run_until(lambda: v.kin.distance_to_target() < 1e-3, timeout_s=60)

    goto(-8.0, 2.0, -0.2)
    assert h.command(M.MAV_CMD_DO_GRIPPER, 1, 1).result == 0 and v.holding_brick
    goto(0.0, 0.0, -0.1)
    assert h.command(M.MAV_CMD_DO_GRIPPER, 1, 0).result == 0 and site.placed_brick_ids() == {10}  # its ACK "lost"
    other = M.MAVLink(None, srcSystem=250, srcComponent=190)  # another sender's command in between
    h.feed(_pack(other, other.command_long_encode(1, 1, M.MAV_CMD_DO_GRIPPER, 0, 1, 1, 0, 0, 0, 0, 0)))
    h.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 100000)  # and another command of ours
    for confirmation in (1, 6, 7):  # resends, also of a later round of the adapter
        assert h.command(M.MAV_CMD_DO_GRIPPER, 1, 0, confirmation=confirmation).result == 0  # ACCEPTED again
    assert site.dropped_bricks == 0 and site.placed_brick_ids() == {10}
    # a new release (confirmation 0) is executed: nothing held now, DENIED
    assert h.command(M.MAV_CMD_DO_GRIPPER, 1, 0).result == M.MAV_RESULT_DENIED


@pytest.mark.asyncio
async def test_the_adapter_counts_confirmation_up_across_its_rounds():
    """A vehicle that ACKs only the 9th transmission: the adapter's second round goes on
    counting (6, 7, 8), so the autopilot knows each is a resend."""
    seen: list[int] = []
    sock = _stray()
    async with MavlinkLink(f"udpin:127.0.0.1:{free_udp_ports(1)[0]}", Clock()) as link:
        port = link.endpoint.port
        mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
        stop = False

        async def vehicle():
            parser = M.MAVLink(None)
            parser.robust_parsing = True
            while not stop:
                sock.sendto(_pack(mav, mav.heartbeat_encode(2, 12, 0, 0, 0)), ("127.0.0.1", port))
                try:
                    while True:
                        data = sock.recv(4096)
                        for m in parser.parse_buffer(data) or []:
                            if m.get_type() == "COMMAND_LONG":
                                seen.append(m.confirmation)
                                if len(seen) == 9:
                                    sock.sendto(_pack(mav, mav.command_ack_encode(m.command, 0, 0, 0, 255, 190)),
                                                ("127.0.0.1", port))
                except BlockingIOError:
                    pass
                await asyncio.sleep(0.01)

        task = asyncio.ensure_future(vehicle())
        try:
            assert await link.wait_for(1, lambda s: s.heartbeat is not None, 2.0)
            v = MavlinkVehicle(link, 1, ack_timeout_s=0.05, link_timeout_s=3.0)
            assert await v._command(M.MAV_CMD_DO_GRIPPER, (1, 0)) == 0
        finally:
            stop = True
            await task
            sock.close()
    assert seen == list(range(9))


# -- signing end to end, and keys never shown ------------------------------------------------------------
@pytest.mark.asyncio
async def test_a_mission_flown_signed_on_the_pymavlink_backend_and_the_key_shown_nowhere(tmp_path, caplog, capsys):
    """Passphrase on the mock, the same key as hex on the mission: a short mission flies
    signed; unsigned and wrongly signed commands sent meanwhile are rejected and counted; the
    key is in no log line, event file, repr, CLI output or error message."""
    caplog.set_level(logging.DEBUG)
    events = tmp_path / "events.jsonl"
    cfg = MissionConfig(uavs=1, max_mission_s=40.0)
    # the default mission (deconflicted): the mock laid out by its plan's pad and spawn
    async with mission_fleet(cfg, speedup=30.0, signing_key=PASSPHRASE) as fleet:
        attacker = _stray()
        plain = M.MAVLink(None, srcSystem=99, srcComponent=1)
        wrong = _signed_encoder(os.urandom(32), sysid=98)

        async def attack():
            await asyncio.sleep(1.0)
            for mav in (plain, wrong):  # force-disarm in the air: would drop the UAV out of the sky
                attacker.sendto(_pack(mav, mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196,
                                                                   0, 0, 0, 0, 0)), fleet.vehicle_addresses[0])

        task = asyncio.ensure_future(attack())
        with open(events, "w", encoding="utf-8") as f:  # noqa: ASYNC230 (a test's own event file)
            log = EventLog(f)
            r = await fly(cfg, fleet.connection_strings, origin=fleet.site_origin, speedup=30.0, log=log,
                          signing_key=KEY.hex())
        await task
        attacker.close()
        stats = fleet.signing_stats(1)
        assert log.of("place_ok") and not log.of("lost") and not r.per_uav[0].lost
        assert stats["ok"] > 20 and stats["unsigned"] >= 1 and stats["bad_signature"] >= 1
        shown = [repr(fleet), repr(fleet.configs[0]), repr(fleet.vehicle(1).config), repr(fleet.vehicle(1)._signer),
                 repr(fleet.vehicle(1)._verifier), str(r.summary())]
    # the CLIs: the mock's banner, and the MAVSDK backend's refusal (one line)
    from skymason.mission.cli import main as skymason
    from skymason.mock_autopilot.cli import main as mock_main

    port = free_udp_ports(1)[0]
    assert await asyncio.to_thread(mock_main, ["--structure", "none", "--duration", "0.2", "--bind-port-base", "0",
                                               "--gcs-port", "0", "--target-port", str(port), "--signing-key", PASSPHRASE]) == 0
    assert await asyncio.to_thread(skymason, ["run", "--backend", "mavsdk", "--signing-key", PASSPHRASE,
                                              "--connect", "udpin://127.0.0.1:1"]) == 2
    out = capsys.readouterr()
    assert "signing on (key not shown)" in out.out
    [refusal] = [ln for ln in out.err.splitlines() if ln.strip()]
    assert "MAVSDK" in refusal and "--backend mavlink" in refusal
    with pytest.raises(ConfigError) as e1:
        await fly(MissionConfig(uavs=1), ["udpin://127.0.0.1:1"], backend="mavsdk", signing_key=PASSPHRASE)
    errors = [str(e1.value)]
    for bad in ("", b"x" * 31):
        try:
            parse_signing_key(bad)
        except SigningKeyError as exc:
            errors.append(str(exc))
    texts = [caplog.text, events.read_text(), out.out, out.err, *shown, *errors]
    for secret in (PASSPHRASE, KEY.hex(), KEY.hex().upper(), repr(KEY), KEY.hex()[:16]):
        for t in texts:
            assert secret not in t


# -- 5. fuzzing, the quick version --------------------------------------------------------------------
def _fuzz_module():
    path = Path(__file__).resolve().parents[1] / "bench" / "fuzz_links.py"
    spec = importlib.util.spec_from_file_location("fuzz_links", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_fuzz_quick_20000_packets():
    """20,000 random, truncated, mutated and valid-CRC packets of every message id: no
    exception escapes, every vehicle still answers, the link keeps its vehicle."""
    fz = _fuzz_module()
    t0 = time.perf_counter()
    mock = fz.fuzz_mock(10_000, seed=11, renew_every=5_000)
    link = fz.fuzz_link(8_000, seed=11)
    udp = fz.fuzz_udp(2_000, seed=11)
    assert mock["exceptions"] == link["exceptions"] == udp["exceptions"] == 0, (mock.get("first_error"), link.get("first_error"))
    assert mock["packets"] + link["packets"] + udp["packets"] == 20_000
    assert mock["not_answering"] == 0
    assert udp["vehicle_remote_unchanged"] and udp["link_address_of_vehicle_unchanged"] and udp["command_after"]
    assert udp["telemetry_after"] > 0 and udp["tick_errors"] == 0 and udp["vehicle_sent_to_stray"] == 0
    assert time.perf_counter() - t0 < 20.0

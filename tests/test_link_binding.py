"""A vehicle's link is not taken by a stranger (issue 20, item 5), and a URL that carries
another system id says so (item 1's duplicate ids on separate ports). 127.0.0.1 only.

Without signing, the pymavlink link binds a system id to the address it heard it from first:
a packet with that id from another address is refused (not acted upon, not fed into the
vehicle's state), logged once and counted; a vehicle whose bound address is silent while a
stranger sends as its id is lost, and the message names the stranger. ``allow_readdress``
(``--allow-readdress``) brings back the old rule: the binding follows a new address after 3 s
of silence. MAVSDK hides addresses: what holds there is tested at the end.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
import logging
import time
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as M

from skymason.mission.config import MissionConfig
from skymason.mission.events import EventLog
from skymason.mission.mavlink_backend import MissionSetupError, fly
from skymason.mock_autopilot.udp import free_udp_ports
from skymason.vehicles.base import VehicleError, VehicleLost
from skymason.vehicles.clock import Clock
from skymason.vehicles.flight_profile import FlightProfile
from skymason.vehicles.mavlink import MavlinkVehicle
from skymason.vehicles.mavlink_link import MavlinkLink
from skymason.vehicles.signing import signing_timestamp
from tests.helpers import mission_fleet

SPEEDUP = 10.0  # the link's clock: its 3 s of silence are 0.3 wall seconds
LAT_REAL, LAT_STRANGER = 473977420, 474977420  # 1e-7 degrees: the stranger claims to be 11 km north


class _Proto(asyncio.DatagramProtocol):
    def __init__(self, sender: Sender) -> None:
        self.sender = sender

    def datagram_received(self, data: bytes, addr: tuple[Any, ...]) -> None:
        for m in self.sender.parser.parse_buffer(data) or []:
            if m.get_type() == "BAD_DATA":
                continue
            self.sender.received.append(m)
            if self.sender.ack_commands and m.get_type() in ("COMMAND_LONG", "COMMAND_INT"):
                self.sender.send(self.sender.mav.command_ack_encode(m.command, M.MAV_RESULT_ACCEPTED, 0, 0, 255, 190))


class Sender:
    """A UDP socket on 127.0.0.1 sending as MAVLink system ``sysid`` to ``port`` (a link's
    ``udpin``): heartbeats and position telemetry at latitude ``lat_e7``; it keeps everything
    it receives and, with ``ack_commands``, ACKs (ACCEPTED) every command it gets."""

    def __init__(self, sysid: int, port: int, lat_e7: int, *, boot_ms: int = 1000, ack_commands: bool = False,
                 spoof_acks: bool = False) -> None:
        self.mav = M.MAVLink(None, srcSystem=sysid, srcComponent=1)
        self.parser = M.MAVLink(None)
        self.parser.robust_parsing = True
        self.port, self.lat_e7, self.boot_ms = port, lat_e7, boot_ms
        self.ack_commands, self.spoof_acks = ack_commands, spoof_acks
        self.received: list[Any] = []
        self.transport: Any = None

    async def open(self) -> Sender:
        loop = asyncio.get_running_loop()
        self.transport, _ = await loop.create_datagram_endpoint(lambda: _Proto(self), local_addr=("127.0.0.1", 0))
        return self

    @property
    def address(self) -> tuple[str, int]:
        return self.transport.get_extra_info("sockname")[:2]

    def send(self, msg: Any) -> None:
        data = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.transport.sendto(data, ("127.0.0.1", self.port))

    def beat(self) -> None:
        """One round: HEARTBEAT, GLOBAL_POSITION_INT (and, spoofing, unasked ACKs of arm and gripper)."""
        self.boot_ms += 20
        self.send(self.mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, M.MAV_STATE_ACTIVE))
        self.send(self.mav.global_position_int_encode(self.boot_ms, self.lat_e7, 85455940, 488000, 0, 0, 0, 0, 0))
        if self.spoof_acks:
            for cmd in (M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_DO_GRIPPER):
                self.send(self.mav.command_ack_encode(cmd, M.MAV_RESULT_ACCEPTED, 0, 0, 255, 190))

    async def talk(self, wall_s: float, period_s: float = 0.02) -> None:
        end = time.monotonic() + wall_s
        while time.monotonic() < end:
            self.beat()
            await asyncio.sleep(period_s)

    def got(self, *types: str) -> list[Any]:
        return [m for m in self.received if not types or m.get_type() in types]

    def close(self) -> None:
        self.transport.close()


def _link(**kw: Any) -> MavlinkLink:
    [port] = free_udp_ports(1)
    return MavlinkLink(f"udpin:127.0.0.1:{port}", Clock(SPEEDUP), **kw)


def _refusals(caplog: pytest.LogCaptureFixture, stranger: Sender) -> list[logging.LogRecord]:
    host, port = stranger.address
    return [r for r in caplog.records if r.levelno == logging.WARNING and f"refused packets from {host}:{port}" in r.getMessage()]


# -- the stranger is refused ---------------------------------------------------------------------
@pytest.mark.asyncio
async def test_a_stranger_claiming_a_silent_vehicles_id_is_refused_logged_once_and_named(caplog):
    caplog.set_level(logging.WARNING, logger="skymason.vehicles.mavlink_link")
    async with _link() as link:
        real = await Sender(1, link.endpoint.port, LAT_REAL).open()
        stranger = await Sender(1, link.endpoint.port, LAT_STRANGER, boot_ms=900_000, spoof_acks=True).open()
        try:
            await real.talk(0.3)
            assert await link.wait_for(1, lambda s: "GLOBAL_POSITION_INT" in s.messages, 2.0)
            s = link.system(1)
            assert s.address == real.address and link.heard_ids() == {1: real.address}
            heard_real_s = s.last_heard_s
            # the vehicle falls silent; the stranger sends as its id for 10 mission seconds (3x the
            # old re-addressing delay), with unasked ACCEPTED acks of arming and the gripper
            talking = asyncio.ensure_future(stranger.talk(1.0))
            disarm = await link.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, (0, 21196), timeout_s=1.5, retries=2)
            grip = await link.command(1, M.MAV_CMD_DO_GRIPPER, (1, 0), timeout_s=1.5, retries=1)
            await talking
            await asyncio.sleep(0.05)
            # not re-bound, nothing of the stranger's in the state, no command of ours acknowledged by it
            assert s.address == real.address
            assert disarm is None and grip is None and not s.acks
            assert s.messages["GLOBAL_POSITION_INT"].lat == LAT_REAL and s.last_heard_s == heard_real_s
            assert not s.boot_clock.duplicate
            # every command went to the bound address; the stranger got nothing at all (not even
            # the ground-station heartbeat)
            assert len(real.got("COMMAND_LONG")) == 3 + 2 and stranger.received == []
            st = link.stats
            assert st["refused_packets"] >= 30 and st["refused_senders"] == 1 and st["readdressed"] == 0
            assert s.refused_from[stranger.address].packets == st["refused_packets"]
            [warning] = _refusals(caplog, stranger)  # once, for all its packets
            text = warning.getMessage()
            assert f"{real.address[0]}:{real.address[1]}" in text and "--allow-readdress" in text
            assert "--signing-key" in text
            # the vehicle adapter: lost (silence), and the message names the stranger
            v = MavlinkVehicle(link, 1, link_timeout_s=3.0)
            with pytest.raises(VehicleLost) as lost:
                v._check_alive()
            msg = str(lost.value)
            host, port = stranger.address
            assert msg.startswith("UAV 1: no message for ") and " s; " in msg and f"{host}:{port} sent as system id 1" in msg
            assert "--allow-readdress" in msg and (await v.health()).alive is False
        finally:
            real.close()
            stranger.close()


@pytest.mark.asyncio
async def test_a_stranger_sending_while_the_vehicle_talks_changes_nothing_but_reveals_a_duplicate():
    """Both send autopilot HEARTBEATs as id 1: the stranger's are refused, but they still
    show the duplicate system id (the adapter refuses to fly it, naming both addresses)."""
    async with _link() as link:
        real = await Sender(1, link.endpoint.port, LAT_REAL).open()
        stranger = await Sender(1, link.endpoint.port, LAT_STRANGER).open()
        try:
            await real.talk(0.1)
            await asyncio.gather(real.talk(0.3), stranger.talk(0.3))
            s = link.system(1)
            assert s.address == real.address and s.messages["GLOBAL_POSITION_INT"].lat == LAT_REAL
            assert s.duplicate is not None and set(s.duplicate) == {real.address, stranger.address}
            with pytest.raises(VehicleError, match="two vehicles answer as system id 1"):
                MavlinkVehicle(link, 1)._refuse_duplicate()
        finally:
            real.close()
            stranger.close()


# -- with the option, the old behaviour ------------------------------------------------------------
@pytest.mark.asyncio
async def test_with_allow_readdress_the_link_follows_a_vehicle_restarted_on_a_new_port(caplog):
    caplog.set_level(logging.WARNING, logger="skymason.vehicles.mavlink_link")
    async with _link(allow_readdress=True) as link:
        old = await Sender(1, link.endpoint.port, LAT_REAL).open()
        new = await Sender(1, link.endpoint.port, LAT_STRANGER, ack_commands=True).open()  # the vehicle, restarted
        try:
            await old.talk(0.3)
            assert await link.wait_for(1, lambda s: s.heartbeat is not None, 2.0)
            s = link.system(1)
            await asyncio.gather(old.talk(0.2), new.talk(0.2))  # both talk: the bound address keeps it
            assert s.address == old.address and link.stats["readdressed"] == 0
            await new.talk(0.5)  # the old address silent for 5 mission seconds: the binding moves
            assert s.address == new.address and link.stats["readdressed"] == 1
            assert s.messages["GLOBAL_POSITION_INT"].lat == LAT_STRANGER
            ack = await link.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, (1,), timeout_s=1.5)
            assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED and new.got("COMMAND_LONG")
            assert any("moved from" in r.getMessage() and "--allow-readdress" in r.getMessage() for r in caplog.records)
        finally:
            old.close()
            new.close()


def _heartbeat(mav: M.MAVLink) -> bytes:
    data = mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, M.MAV_STATE_ACTIVE).pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return data


@pytest.mark.asyncio
async def test_with_signing_an_authentic_packet_moves_the_binding_an_accepted_unsigned_one_does_not():
    key = hashlib.sha256(b"binding").digest()
    link = MavlinkLink("udpin:127.0.0.1:0", Clock(), signing_key=key, accept_unsigned=True)
    a, b, c = ("127.0.0.1", 15001), ("127.0.0.1", 15002), ("127.0.0.1", 15003)
    plain = M.MAVLink(None, srcSystem=1, srcComponent=1)
    link._feed(_heartbeat(plain), a)  # unsigned, accepted (accept_unsigned): binds the first address
    assert link.system(1).address == a
    link._feed(_heartbeat(plain), b)  # unsigned from elsewhere: refused
    assert link.system(1).address == a and link.stats["refused_packets"] == 1
    signed = M.MAVLink(None, srcSystem=1, srcComponent=1)
    signed.signing.secret_key, signed.signing.sign_outgoing = key, True
    signed.signing.timestamp = signing_timestamp(time.time())
    link._feed(_heartbeat(signed), c)  # authentic: the vehicle is where it signs from, at once
    assert link.system(1).address == c and link.stats["readdressed"] == 1


# -- a mission sends nothing to a stranger ----------------------------------------------------------
@pytest.mark.asyncio
async def test_a_mission_sends_no_command_to_a_stranger_claiming_a_silent_uav(monkeypatch):
    """UAV 2 of a two-UAV mission falls silent (a mock outage); meanwhile a process on
    127.0.0.1 sends as system id 2 to the mission's link, with position telemetry and unasked
    ACCEPTED acks. The mission sends it nothing, takes nothing from it, and logs UAV 2 lost
    with the stranger's address; UAV 1 goes on."""
    links: list[MavlinkLink] = []
    real_open = MavlinkLink.open

    async def recording_open(self: MavlinkLink) -> MavlinkLink:
        links.append(self)
        return await real_open(self)

    monkeypatch.setattr(MavlinkLink, "open", recording_open)
    cfg = MissionConfig(uavs=2, max_mission_s=60.0)
    speedup = 30.0
    async with mission_fleet(cfg, speedup=speedup) as fleet:
        stranger = await Sender(2, fleet.client_ports[1], LAT_STRANGER, boot_ms=900_000, spoof_acks=True).open()
        attack = asyncio.Event()
        seen: dict[str, Any] = {}

        def start_attack() -> None:
            fleet.outage(2, 60.0)  # 60 mission s (2 s wall) of silence from UAV 2's own address: past the 1 s wall floor
            attack.set()

        async def attacker() -> None:
            await attack.wait()
            end = time.monotonic() + 50.0 / speedup
            while time.monotonic() < end:
                stranger.beat()
                await asyncio.sleep(0.01)
            s = links[1].system(2)
            seen.update(address=s.address, lat=s.messages["GLOBAL_POSITION_INT"].lat, stats=links[1].stats)

        task = asyncio.ensure_future(attacker())
        log = EventLog()
        try:
            await fly(cfg, fleet.connection_strings, origin=fleet.site_origin, speedup=speedup, log=log,
                      on_start=lambda clock: clock.call_at(5.0, start_attack))
            await asyncio.wait_for(task, 10.0)
        finally:
            task.cancel()
            stranger.close()
        assert seen["address"] == fleet.vehicle_addresses[1]  # still bound to the vehicle's own socket
        assert seen["lat"] != LAT_STRANGER and seen["stats"]["refused_packets"] > 20
        assert stranger.received == []  # no command, no heartbeat: nothing reached the stranger
        host, port = stranger.address
        lost = [e for e in log.of("lost") if e["uav"] == 2]
        assert lost and f"{host}:{port} sent as system id 2" in lost[0]["reason"], log.of("lost")
        assert log.of("place_ok")


# -- a URL that carries another system id -----------------------------------------------------------
@pytest.mark.asyncio
async def test_a_url_carrying_system_id_1_for_uav_2_says_so_and_heard_ids_show_it_twice():
    """ArduPilot SITL instances all start as system id 1: two of them on two URLs, flown as
    UAVs 1 and 2. UAV 2's URL carries id 1: a set-up error that says so (not "no heartbeat")."""
    first = mission_fleet(MissionConfig(uavs=1, deconflict=False), speedup=30.0, autopilot="ardupilot")
    second = mission_fleet(MissionConfig(uavs=1, deconflict=False), speedup=30.0, autopilot="ardupilot")
    async with first, second:
        clock = Clock(30.0)
        urls = [first.connection_strings[0], second.connection_strings[0]]
        async with MavlinkLink(urls[0], clock) as one, MavlinkLink(urls[1], clock) as two:
            v = MavlinkVehicle(two, 2, connect_timeout_s=3.0)
            with pytest.raises(VehicleError) as e:
                await v.start()
            assert not isinstance(e.value, VehicleLost)
            assert str(e.value) == (f"UAV 2: URL {urls[1]} carries system id 1, not 2: give each vehicle its own id "
                                    "(ArduPilot SYSID_THISMAV, PX4 MAV_SYS_ID), or connect it as UAV 1")
            assert await one.wait_for(1, lambda s: s.heartbeat is not None, 3.0)
            # the same id on two links, at two addresses: two vehicles with one id
            assert one.heard_ids() == {1: first.vehicle_addresses[0]} and two.heard_ids() == {1: second.vehicle_addresses[0]}
        # through fly(): the mission refuses to start, with the same words
        with pytest.raises(MissionSetupError, match=r"carries system id 1, not 2: give each vehicle its own id"):
            await fly(MissionConfig(uavs=2, deconflict=False), urls, speedup=30.0, origin=first.site_origin,
                      profile=FlightProfile(connect_timeout_s=3.0))


@pytest.mark.asyncio
async def test_silence_on_a_url_is_still_no_heartbeat():
    async with _link() as link:
        with pytest.raises(VehicleLost, match="no heartbeat within 1 s"):
            await MavlinkVehicle(link, 2, connect_timeout_s=1.0, wall_floor_s=0.0).start()


# -- the command line ---------------------------------------------------------------------------------
def test_allow_readdress_reaches_the_links(monkeypatch):
    from skymason.mission import mavlink_backend
    from skymason.mission.cli import main
    from skymason.mission.cli_options import build_parser

    p = build_parser()
    assert p.parse_args(["run", "--backend", "mavlink", "--connect", "udpin:127.0.0.1:1"]).allow_readdress is False
    assert p.parse_args(["run", "--allow-readdress"]).allow_readdress is True
    got: dict[str, Any] = {}

    async def fake_fly(cfg: Any, urls: Any, **kw: Any) -> Any:
        got.update(kw)
        raise MissionSetupError("stop here")

    monkeypatch.setattr(mavlink_backend, "fly", fake_fly)
    assert main(["run", "--backend", "mavlink", "--allow-readdress", "--connect", "udpin:127.0.0.1:1"]) != 0
    assert got["allow_readdress"] is True
    opened: list[MavlinkLink] = []

    async def no_open(self: MavlinkLink) -> MavlinkLink:
        opened.append(self)
        raise MissionSetupError("stop here")

    monkeypatch.setattr(MavlinkLink, "open", no_open)
    for allow in (False, True):
        with pytest.raises(MissionSetupError):
            asyncio.run(mavlink_backend._connect("mavlink", ["udpin:127.0.0.1:1"], 1, Clock(), [], None, [],
                                                 allow_readdress=allow))
        assert opened[-1].allow_readdress is allow


# -- MAVSDK: what holds there ---------------------------------------------------------------------------
def _command_long(mav_direct_message: Any, target: int) -> Any:
    return mav_direct_message(message_name="COMMAND_LONG", system_id=0, component_id=0, target_system_id=target,
                              target_component_id=1, fields_json=json.dumps(
                                  {"target_system": target, "target_component": 1, "command": 400, "confirmation": 0,
                                   **{f"param{i}": 0.0 for i in range(1, 8)}}))


@pytest.mark.asyncio
async def test_mavsdk_hides_addresses_a_stranger_gets_the_commands_and_is_told_only_by_its_boot_clock():
    """What the MAVSDK backend can and cannot do about a stranger (documented in
    vehicles/mavsdk_connection.py): MAVSDK sends a system's commands to every address its id
    was heard from, the stranger's too, and merges both senders' telemetry; nothing binds
    an id to an address. What tells two senders apart there is their boot clocks, at start-up
    (tests/test_mavsdk_vehicle.py::test_two_autopilots_with_one_system_id_are_refused); and a
    URL that carries another id says so."""
    pytest.importorskip("mavsdk")
    from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkMessage

    from skymason.vehicles.mavsdk_connection import MavsdkConnection
    from skymason.vehicles.mavsdk_vehicle import MavsdkVehicle

    [port] = free_udp_ports(1)
    url = f"udpin://127.0.0.1:{port}"
    conn = await MavsdkConnection(url).open()
    real = await Sender(1, port, LAT_REAL).open()
    stranger = await Sender(1, port, LAT_STRANGER, boot_ms=900_000).open()
    try:
        await real.talk(0.3)
        await asyncio.gather(real.talk(0.3), stranger.talk(0.3))
        assert await conn.run(conn.heard_ids) == {1: None}  # one system: MAVSDK cannot tell them apart
        [system] = [s for s in await conn.run(conn.systems) if s.get_system_id() == 1]
        direct = await conn.run(MavlinkDirect, system)
        await conn.run(direct.send_message, _command_long(MavlinkMessage, 1))
        await asyncio.sleep(0.3)
        assert real.got("COMMAND_LONG") and stranger.got("COMMAND_LONG")  # the stranger gets the command too
        # the adapter: UAV 2 expected on this URL, which carries id 1
        v = MavsdkVehicle(conn, 2, Clock(30.0), connect_timeout_s=3.0)
        try:
            with pytest.raises(VehicleError) as e:
                await v.start()
            assert not isinstance(e.value, VehicleLost)
            assert f"URL {url} carries system id 1, not 2" in str(e.value)
        finally:
            await v.close()
    finally:
        real.close()
        stranger.close()
        await conn.close()


@pytest.mark.asyncio
async def test_a_companion_computers_heartbeat_routed_by_the_autopilot_is_no_other_vehicle():
    """ArduPilot routes MAVLink between its ports: a companion computer (or a site process, a
    second ground station) on SERIAL1/SERIAL2 is heard on the mission's SERIAL0 link too, with
    its own system id (SITL showed it: the tier's watcher, id 245, made a URL 'carry system
    ids 1 and 245'). A HEARTBEAT whose autopilot is MAV_AUTOPILOT_INVALID is no vehicle: not
    in heard_ids, no duplicate, and the refusal names only the vehicle ids."""
    async with _link() as link:
        port = int(link.url.rsplit(":", 1)[1])
        vehicle = await Sender(1, port, LAT_REAL).open()
        companion = await Sender(245, port, LAT_REAL).open()
        try:
            for _ in range(5):
                vehicle.beat()
                companion.send(companion.mav.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID,
                                                              0, 0, M.MAV_STATE_ACTIVE))
                await asyncio.sleep(0.02)
            assert await link.wait_for(245, lambda s: s.heartbeat is not None, 3.0)
            assert list(link.heard_ids()) == [1]
            v = MavlinkVehicle(link, 2, connect_timeout_s=1.0, wall_floor_s=0.0)
            with pytest.raises(VehicleError, match=r"carries system id 1, not 2"):
                await v.start()
        finally:
            vehicle.close()
            companion.close()

"""The mock fleet over real loopback UDP, driven by a non-blocking asyncio pymavlink client, and its CLI."""

from __future__ import annotations

import asyncio
import math
import os
import signal
import sys

import pytest
from pymavlink.dialects.v20 import common as M

from skymason.mock_autopilot.cli import build_parser, fleet_from_args, main, parse_crash, parse_outage
from skymason.mock_autopilot.errors import ConfigError, FaultSpecError
from skymason.mock_autopilot.fleet import MockFleet, SpawnLayout
from skymason.vehicles.geo import DEFAULT_HOME, ned_to_global
from skymason.mock_autopilot.site import Site, SiteSlot
from skymason.vehicles.site_protocol import SITE_REQUEST_PAYLOAD_TYPE, decode_site_state, pad_payload
from skymason.mock_autopilot.udp import free_udp_ports

SITE = Site([SiteSlot(1, 0.0, 0.0, -0.1), SiteSlot(2, 0.0, 0.3, -0.1)], (-8.0, 1.8, 0.0))


@pytest.mark.asyncio
async def test_fleet_of_three_heartbeats_and_commands_reach_the_right_vehicle(mock_fleet, mavlink_client):
    fleet = await mock_fleet(3, site=SITE, speedup=20)
    assert fleet.connection_strings == [f"udpin:127.0.0.1:{p}" for p in fleet.client_ports]
    assert fleet.mavsdk_connection_strings[0] == f"udpin://127.0.0.1:{fleet.client_ports[0]}"
    clients = [await mavlink_client(p) for p in fleet.client_ports]
    for k, c in enumerate(clients, start=1):
        hb = await c.recv_match("HEARTBEAT", timeout=5)
        assert hb.get_srcSystem() == k and hb.get_srcComponent() == 1 and hb.autopilot == M.MAV_AUTOPILOT_PX4
    # shared home = site origin; spawns on a line eastwards
    home = await clients[2].recv_match("HOME_POSITION", timeout=5)
    assert home.latitude == round(DEFAULT_HOME.lat_deg * 1e7)
    lpn = await clients[2].recv_match("LOCAL_POSITION_NED", timeout=5)
    assert (lpn.x, lpn.y, lpn.z) == pytest.approx(SpawnLayout().position(3))
    # arm UAV 2 only
    ack = await clients[1].command_long(2, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == M.MAV_RESULT_ACCEPTED and ack.get_srcSystem() == 2
    assert [v.armed for v in fleet.vehicles] == [False, True, False]
    hb = await clients[1].recv_match("HEARTBEAT", condition=lambda m: m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, timeout=5)
    assert hb.get_srcSystem() == 2
    # a command for system 3 sent down UAV 1's link is ignored
    clients[0].send(clients[0].mav.command_long_encode(3, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0), 1)
    await asyncio.sleep(0.2)
    assert not fleet.vehicle(3).armed and not fleet.vehicle(1).armed
    # takeoff and reposition UAV 2; watch it arrive in GLOBAL_POSITION_INT
    ack = await clients[1].command_long(2, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    assert ack.result == 0
    await clients[1].recv_match("GLOBAL_POSITION_INT", condition=lambda m: m.relative_alt >= 2490, timeout=10)
    g = ned_to_global(DEFAULT_HOME, (6.0, 3.0, -3.0))
    clients[1].send(clients[1].mav.command_int_encode(2, 1, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_DO_REPOSITION, 0, 0, -1, 1, 0, math.nan,
                                                      round(g.lat_deg * 1e7), round(g.lon_deg * 1e7), g.alt_m), 2)
    ack = await clients[1].recv_match("COMMAND_ACK", condition=lambda m: m.command == M.MAV_CMD_DO_REPOSITION, timeout=5)
    assert ack.result == 0
    lat, lon = round(g.lat_deg * 1e7), round(g.lon_deg * 1e7)
    await clients[1].recv_match("GLOBAL_POSITION_INT", condition=lambda m: abs(m.lat - lat) <= 1 and abs(m.lon - lon) <= 1, timeout=10)
    assert fleet.vehicle(2).position == pytest.approx((6.0, 3.0, -3.0), abs=0.05)
    # site state on request over UDP
    clients[0].send(clients[0].mav.tunnel_encode(1, 1, SITE_REQUEST_PAYLOAD_TYPE, 0, pad_payload(b"")), 1)
    t = await clients[0].recv_match("TUNNEL", timeout=5)
    assert decode_site_state([t], SITE.brick_ids) == set()


@pytest.mark.asyncio
async def test_shared_port_is_one_bus(mock_fleet, mavlink_client):
    fleet = await mock_fleet(3, speedup=20, shared_port=True)
    assert len(set(fleet.client_ports)) == 1
    c = await mavlink_client(fleet.client_ports[0])
    await c.wait_heartbeats({1, 2, 3}, timeout=5)
    # like pymavlink's udpin, send everything to one vehicle's address: the bus delivers it
    c.addresses[3] = c.addresses[1]
    ack = await c.command_long(3, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.get_srcSystem() == 3 and ack.result == 0
    assert [v.armed for v in fleet.vehicles] == [False, False, True]


@pytest.mark.asyncio
async def test_fleet_faults_api_and_scheduled_crash(mock_fleet, mavlink_client):
    fleet = await mock_fleet(2, speedup=20, crashes={2: 20.0})
    c1 = await mavlink_client(fleet.client_ports[0])
    c2 = await mavlink_client(fleet.client_ports[1])
    await c1.recv_match("HEARTBEAT", timeout=5)
    await c2.recv_match("HEARTBEAT", timeout=5)
    fleet.outage(1, duration_s=20.0)  # 1 s wall
    await asyncio.sleep(0.1)
    n = len(c1.history)
    await asyncio.sleep(0.5)
    assert len(c1.history) == n  # silent
    await c1.recv_match("HEARTBEAT", timeout=3)  # back after the outage
    await asyncio.sleep(max(0.0, (21.0 - fleet.now_s()) / 20))
    assert fleet.vehicle(2).crashed
    n = len(c2.history)
    await asyncio.sleep(0.3)
    assert len(c2.history) == n
    fleet.crash(1)
    assert fleet.vehicle(1).crashed
    with pytest.raises(ConfigError, match="no UAV 5"):
        fleet.crash(5)


@pytest.mark.asyncio
async def test_packet_loss_link_still_works_with_resends(mock_fleet, mavlink_client):
    fleet = await mock_fleet(1, speedup=20, packet_loss_pct=30.0, seed=4)
    c = await mavlink_client(fleet.client_ports[0])
    await c.recv_match("HEARTBEAT", timeout=5)
    ack = await c.command_long(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=0.3, retries=20)
    assert ack.result == 0 and fleet.vehicle(1).armed


def test_fault_spec_parsing():
    assert parse_crash("2@30") == (2, 30.0)
    assert parse_outage("1@10:5.5") == (1, 10.0, 5.5)
    for bad in ("2", "x@1", "0@3"):
        with pytest.raises(FaultSpecError, match="--crash"):
            parse_crash(bad)
    with pytest.raises(FaultSpecError, match="K@T:D"):
        parse_outage("1@10")
    args = build_parser().parse_args(["--vehicles", "2", "--crash", "3@1", "--structure", "none"])
    with pytest.raises(ConfigError, match="fault for UAV 3"):
        fleet_from_args(args)


def test_cli_defaults_match_px4_sitl():
    args = build_parser().parse_args([])
    assert (args.vehicles, args.autopilot, args.target_port, args.bind_port_base, args.target_host) == (1, "px4", 14540, 18570, "127.0.0.1")
    assert args.structure == "icuas2020" and args.duration is None and not args.shared_port


def test_cli_main_runs_for_duration_and_reports_errors(capsys):
    port = free_udp_ports(1)[0]
    rc = main(["--vehicles", "2", "--structure", "none", "--duration", "0.3", "--bind-port-base", "0",
               "--target-port", str(port), "--speedup", "10", "--autopilot", "ardupilot"])
    out = capsys.readouterr().out
    assert rc == 0 and "UAV 2" in out and f"sends to 127.0.0.1:{port + 1}" in out
    assert main(["--outage", "nonsense", "--structure", "none", "--duration", "0"]) == 2
    assert "--outage expects" in capsys.readouterr().err


@pytest.mark.asyncio
async def test_cli_subprocess_exits_cleanly_on_sigterm(mavlink_client):
    port = free_udp_ports(1)[0]
    c = await mavlink_client(port)
    env = dict(os.environ, PYTHONPATH=os.getcwd())
    p = await asyncio.create_subprocess_exec(sys.executable, "-m", "skymason.mock_autopilot", "--structure", "none", "--bind-port-base", "0",
                                             "--target-port", str(port), "-q", env=env)
    try:
        hb = await c.recv_match("HEARTBEAT", timeout=20)
        assert hb.get_srcSystem() == 1
        p.send_signal(signal.SIGTERM)
        assert await asyncio.wait_for(p.wait(), 10) == 0
    finally:
        if p.returncode is None:
            p.kill()
            await p.wait()


@pytest.mark.asyncio
async def test_shared_port_bus_delivers_a_packet_sent_to_every_vehicle_once():
    """A client (MAVSDK) that sends each packet to every vehicle address of a shared-port fleet."""
    import socket

    from pymavlink.dialects.v20 import common as mavlink2

    from skymason.mock_autopilot.fleet import MockFleet

    async with MockFleet(2, shared_port=True, speedup=10) as fleet:
        mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
        data = mav.command_long_encode(1, 1, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav)
        before = [ep.datagrams_in for ep in fleet.endpoints]
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind(("127.0.0.1", 0))
            for addr in fleet.vehicle_addresses:
                sock.sendto(data, addr)
            await asyncio.sleep(0.2)
        finally:
            sock.close()
        assert [ep.datagrams_in - b for ep, b in zip(fleet.endpoints, before)] == [1, 1]
        assert fleet.vehicle(1).armed and not fleet.vehicle(2).armed


@pytest.mark.asyncio
async def test_first_sysid_for_separate_mock_processes():
    from skymason.vehicles.clock import Clock
    from skymason.vehicles.mavlink_link import MavlinkLink

    async with MockFleet(n=2, first_sysid=5) as fleet:
        assert [v.system_id for v in fleet.vehicles] == [5, 6]
        async with MavlinkLink(fleet.connection_strings[1], Clock()) as link:
            assert await link.wait_for(6, lambda s: s.heartbeat is not None, 5.0)
    with pytest.raises(Exception, match="system ids 250..251 do not fit"):
        MockFleet(n=2, first_sysid=250)

"""Sans-IO tests of the mock autopilot: bytes from a pymavlink encoder and sim time in, bytes out."""

from __future__ import annotations

import doctest
import math
import random

import pytest
from pymavlink.dialects.v20 import common as M

import skymason.vehicles.geo
import skymason.vehicles.site_protocol
from skymason.mock_autopilot.errors import ConfigError, SiteError, SiteProtocolError
from skymason.vehicles.geo import DEFAULT_HOME, GeoOrigin, global_to_ned, ned_to_global
from skymason.mock_autopilot.gripper import Gripper, GripperOutcome
from skymason.mock_autopilot.modes import px4_custom_mode
from skymason.mock_autopilot.site import Site, SiteSlot, site_from_structure
from skymason.vehicles.site_protocol import (
    SITE_REQUEST_PAYLOAD_TYPE,
    SITE_STATE_PAYLOAD_TYPE,
    SLOTS_PER_CHUNK,
    SiteStateAssembler,
    decode_site_state,
    decode_site_state_payload,
    encode_site_request,
    encode_site_state,
    pad_payload,
)
from skymason.mock_autopilot.testing import VehicleHarness
from skymason.mock_autopilot.vehicle import MockVehicle, VehicleConfig

STOCK = (-8.0, 2.0, 0.0)
SLOTS = [SiteSlot(10, 0.0, 0.0, -0.1), SiteSlot(11, 0.0, 1.0, -0.1), SiteSlot(12, 0.0, 0.0, -0.3)]


def make(autopilot: str = "px4", *, fail_prob: float = 0.0, seed: int = 0, sysid: int = 1, site: Site | None = None, **kw) -> VehicleHarness:
    site = site if site is not None else Site(SLOTS, STOCK)
    v = MockVehicle(VehicleConfig(sysid, autopilot=autopilot, fail_prob=fail_prob, seed=seed, spawn=(-5.0, 0.0, 0.0), **kw), site)
    h = VehicleHarness(v)
    h.run(1.0)
    return h


def acked(ack) -> int:
    assert ack is not None, "no COMMAND_ACK"
    return ack.result


def fly_to_local(h: VehicleHarness, n: float, e: float, d: float) -> None:
    """Reposition over COMMAND_INT (global frame) and run until there."""
    g = ned_to_global(DEFAULT_HOME, (n, e, d))
    ack = h.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_INT, -1, 1, 0, math.nan,
                        round(g.lat_deg * 1e7), round(g.lon_deg * 1e7), g.alt_m)
    assert acked(ack) == M.MAV_RESULT_ACCEPTED
    assert h.run_until(lambda: h.vehicle.kin.distance_to_target() < 1e-3, timeout_s=120)
    p = h.vehicle.position
    assert (p.north_m, p.east_m, p.down_m) == pytest.approx((n, e, d), abs=0.01)


def airborne(h: VehicleHarness, alt: float = 2.5) -> None:
    assert acked(h.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == M.MAV_RESULT_ACCEPTED
    if h.vehicle.px4:
        assert acked(h.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, DEFAULT_HOME.alt_m + alt)) == 0
    else:
        assert acked(h.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)) == 0
        assert acked(h.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt)) == 0
    assert h.run_until(lambda: h.vehicle.position.down_m <= -alt + 0.01, timeout_s=30)


# ---------------------------------------------------------------------- geo & site ---
def test_doctests_of_geo_and_site_protocol():
    for mod in (skymason.vehicles.geo, skymason.vehicles.site_protocol):
        assert doctest.testmod(mod).failed == 0


@pytest.mark.parametrize("ned", [(0.0, 0.0, 0.0), (12.5, -40.0, -3.0), (-300.0, 250.0, 10.0), (1000.0, 1000.0, -50.0)])
def test_geo_round_trip(ned):
    o = GeoOrigin(47.397742, 8.545594, 488.0)
    g = ned_to_global(o, ned)
    assert g.alt_m == pytest.approx(o.alt_m - ned[2])
    assert tuple(global_to_ned(o, *g)) == pytest.approx(ned, abs=1e-6)


def test_geo_scale_is_metres():
    o = DEFAULT_HOME
    g = ned_to_global(o, (111.0, 0.0, 0.0))
    assert g.lat_deg - o.lat_deg == pytest.approx(111.0 / 6371000.0 * 180 / math.pi, rel=1e-6)
    east = ned_to_global(o, (0.0, 100.0, 0.0))
    assert global_to_ned(o, east.lat_deg, east.lon_deg, o.alt_m).east_m == pytest.approx(100.0, abs=1e-6)


def test_site_rejects_duplicate_ids_and_site_from_structure_duck_types():
    with pytest.raises(SiteError, match="brick id 1 appears twice"):
        Site([SiteSlot(1, 0, 0, 0), SiteSlot(1, 1, 1, 0)], (0, 0, 0))

    class P:
        def __init__(self, n, e, d):
            self.north_m, self.east_m, self.down_m = n, e, d

    class B:
        def __init__(self, i, pose):
            self.id, self.pose = i, pose

    class S:
        bricks = (B(7, P(1, 2, -0.1)), B(3, P(1, 3, -0.1)))
        stock = P(-8, 1.8, 0)

    site = site_from_structure(S())
    assert site.brick_ids == (7, 3)
    assert site.stock == (-8.0, 1.8, 0.0)
    assert site.slots[1] == SiteSlot(3, 1.0, 3.0, -0.1)
    with pytest.raises(SiteError, match="not a structure"):
        site_from_structure(object())


def test_site_protocol_round_trip_and_chunking():
    ids = list(range(100, 100 + 2500))
    placed = {0, 1, 991, 992, 1500, 2499}
    chunks = encode_site_state(placed, len(ids))
    assert len(chunks) == 3 and all(len(c) <= 128 for c in chunks)
    assert [decode_site_state_payload(c).first_slot_index for c in chunks] == [0, SLOTS_PER_CHUNK, 2 * SLOTS_PER_CHUNK]
    assert decode_site_state(chunks, ids) == {ids[i] for i in placed}
    asm = SiteStateAssembler(ids)
    asm.feed(chunks[0])
    assert not asm.complete
    for c in chunks[1:]:
        asm.feed(pad_payload(c))  # padding is harmless
    assert asm.complete and asm.placed_ids == {ids[i] for i in placed}
    empty = encode_site_state([], 0)
    assert decode_site_state(empty, []) == set()
    assert encode_site_request() == b""
    with pytest.raises(SiteProtocolError, match="describes 2500 slots but the structure has 3"):
        decode_site_state(chunks, [1, 2, 3])
    with pytest.raises(SiteProtocolError, match="header"):
        decode_site_state_payload(b"\x01")
    with pytest.raises(SiteProtocolError, match="outside"):
        encode_site_state([5], 3)


# ------------------------------------------------------------------------- gripper ---
def test_gripper_contract_table():
    site = Site(SLOTS, STOCK)
    g = Gripper(site, 1, fail_prob=0.0, rng=random.Random(0))
    assert g.grab(0.0, 0.0, -2.0).outcome is GripperOutcome.NOTHING_TO_GRAB
    assert g.release(0.0, 0.0, -0.1, 0.0).outcome is GripperOutcome.NOTHING_HELD
    assert g.grab(-8.5, 2.5, -0.4).outcome is GripperOutcome.GRABBED  # 0.7 m off, 0.4 m up
    assert g.grab(-8.5, 2.5, -0.4).outcome is GripperOutcome.ALREADY_HOLDING
    assert g.release(5.0, 5.0, -0.2, 1.0).outcome is GripperOutcome.DROPPED  # nowhere
    assert site.dropped_bricks == 1 and not g.holding
    g.grab(*STOCK)
    r = g.release(0.1, 0.1, -0.15, 2.0)  # 0.14 m off, 0.05 m above brick 10's centre
    assert r.outcome is GripperOutcome.PLACED and r.brick_id == 10 and r.mav_result == M.MAV_RESULT_ACCEPTED
    g.grab(*STOCK)
    r = g.release(0.0, 0.0, -0.3, 3.0)  # exactly at brick 12 (layer 1): nearest slot wins
    assert r.outcome is GripperOutcome.PLACED and r.brick_id == 12
    g.grab(*STOCK)
    r = g.release(0.0, 0.0, -0.35, 4.0)
    assert r.outcome is GripperOutcome.DROPPED_ON_FILLED and r.mav_result == M.MAV_RESULT_DENIED
    assert site.dropped_bricks == 2
    assert site.placed_brick_ids() == {10, 12}
    assert g.command(7, *STOCK, 0.0).outcome is GripperOutcome.INVALID_ACTION
    # tolerances: 0.31 m off horizontally or 0.65 m above does not match
    g.grab(*STOCK)
    assert g.release(0.0, 1.31, -0.1, 5.0).outcome is GripperOutcome.DROPPED
    g.grab(*STOCK)
    assert g.release(0.0, 1.0, -0.75, 5.0).outcome is GripperOutcome.DROPPED
    # grab zone: 1.01 m off or 0.55 m up is out
    assert g.grab(-8.0, 3.01, 0.0).outcome is GripperOutcome.NOTHING_TO_GRAB
    assert g.grab(-8.0, 2.0, -0.55).outcome is GripperOutcome.NOTHING_TO_GRAB


def test_gripper_failure_probability_is_seeded_and_close_to_p():
    def trial(seed):
        site = Site([], STOCK)
        g = Gripper(site, 1, fail_prob=0.25, rng=random.Random(seed))
        outcomes = []
        for _ in range(2000):
            r = g.grab(*STOCK)
            outcomes.append(r.outcome)
            g.holding = False
        return outcomes

    a = trial(1)
    assert a == trial(1)
    fails = sum(o is GripperOutcome.GRAB_FAILED for o in a) / len(a)
    assert 0.21 < fails < 0.29
    site = Site(SLOTS[:1], STOCK)
    g = Gripper(site, 1, fail_prob=1.0, rng=random.Random(0))
    g.holding = True
    r = g.release(0.0, 0.0, -0.1, 0.0)
    assert r.outcome is GripperOutcome.RELEASE_FAILED and r.mav_result == M.MAV_RESULT_FAILED and g.holding
    with pytest.raises(ConfigError, match=r"\[0, 1\]"):
        Gripper(site, 1, fail_prob=1.5, rng=random.Random(0))


# ----------------------------------------------------------------- vehicle basics ---
def test_telemetry_streams_and_identity():
    h = make()
    got = h.run(5.0)
    types = {m.get_type() for m in got}
    for t in ("HEARTBEAT", "SYS_STATUS", "EXTENDED_SYS_STATE", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE",
              "HOME_POSITION", "BATTERY_STATUS", "GPS_RAW_INT", "TUNNEL", "MISSION_CURRENT"):
        assert t in types, t
    assert all(m.get_srcSystem() == 1 and m.get_srcComponent() == 1 for m in got)
    hbs = [m for m in got if m.get_type() == "HEARTBEAT"]
    assert 4 <= len(hbs) <= 6  # 1 Hz in sim time
    hb = hbs[-1]
    assert hb.autopilot == M.MAV_AUTOPILOT_PX4 and hb.type == M.MAV_TYPE_QUADROTOR
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == px4_custom_mode(4, 3)  # Hold
    sys = next(m for m in got if m.get_type() == "SYS_STATUS")
    assert sys.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    assert sys.onboard_control_sensors_health == sys.onboard_control_sensors_present
    gps = next(m for m in got if m.get_type() == "GPS_RAW_INT")
    assert gps.fix_type == M.GPS_FIX_TYPE_3D_FIX
    home = next(m for m in got if m.get_type() == "HOME_POSITION")  # where it booted, 5 m south of the site origin
    from skymason.vehicles.geo import ned_to_global
    from skymason.planner.geometry import Ned

    g = ned_to_global(DEFAULT_HOME, Ned(-5.0, 0.0, 0.0))
    assert (home.latitude, home.longitude, home.altitude) == (round(g.lat_deg * 1e7), round(g.lon_deg * 1e7), 488000)
    assert (home.x, home.y, home.z) == pytest.approx((-5.0, 0.0, 0.0))
    lpn = [m for m in got if m.get_type() == "LOCAL_POSITION_NED"][-1]
    assert (lpn.x, lpn.y, lpn.z) == pytest.approx((-5.0, 0.0, 0.0))
    ess = next(m for m in got if m.get_type() == "EXTENDED_SYS_STATE")
    assert ess.landed_state == M.MAV_LANDED_STATE_ON_GROUND


def test_request_message_autopilot_version_and_message_interval():
    h = make()
    replies = h.send(h.gcs.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0))
    assert [m.get_type() for m in replies][:2] == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
    caps = replies[1].capabilities
    for bit in (M.MAV_PROTOCOL_CAPABILITY_MISSION_INT, M.MAV_PROTOCOL_CAPABILITY_MAVLINK2, M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT):
        assert caps & bit
    assert acked(h.command(M.MAV_CMD_REQUEST_MESSAGE, 9999)) == M.MAV_RESULT_UNSUPPORTED
    # 2 Hz heartbeat, then off
    assert acked(h.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HEARTBEAT, 500_000)) == 0
    n = sum(m.get_type() == "HEARTBEAT" for m in h.run(10.0))
    assert 18 <= n <= 22
    assert acked(h.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HEARTBEAT, -1)) == 0
    assert sum(m.get_type() == "HEARTBEAT" for m in h.run(10.0)) == 0
    # legacy REQUEST_DATA_STREAM is harmless
    assert h.send(h.gcs.request_data_stream_encode(1, 1, 0, 4, 1)) == []


def test_wall_rate_cap_limits_streams_at_high_speedup():
    v = MockVehicle(VehicleConfig(1, speedup=100.0), Site([], STOCK))
    h = VehicleHarness(v)
    got = h.run(100.0)  # 1 s of wall time at 100x
    gpi = sum(m.get_type() == "GLOBAL_POSITION_INT" for m in got)
    assert 40 <= gpi <= 52  # capped at 50 Hz wall instead of 10 Hz x 100
    assert sum(m.get_type() == "HEARTBEAT" for m in got) <= 11


def test_arm_takeoff_reposition_arrival_and_land():
    h = make()
    assert acked(h.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)) == M.MAV_RESULT_DENIED
    assert acked(h.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == M.MAV_RESULT_ACCEPTED
    assert h.vehicle.armed
    assert acked(h.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)) == 0
    assert h.vehicle.mode.name == "TAKEOFF"
    h.run(1.0)
    assert h.vehicle.landed_state == M.MAV_LANDED_STATE_TAKEOFF
    h.run(2.0)  # MIS_TAKEOFF_ALT 2.5 m at 1 m/s
    assert h.vehicle.position.down_m == pytest.approx(-2.5)
    assert h.vehicle.mode.name == "HOLD" and h.vehicle.landed_state == M.MAV_LANDED_STATE_IN_AIR
    # disarm in the air is refused
    assert acked(h.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)) == M.MAV_RESULT_DENIED
    # reposition 20 m north at 2 m/s: 10 s
    g = ned_to_global(DEFAULT_HOME, (15.0, 0.0, -4.0))
    ack = h.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_INT, -1, 1, 0, math.nan,
                        round(g.lat_deg * 1e7), round(g.lon_deg * 1e7), g.alt_m)
    assert acked(ack) == 0
    h.run(5.0)
    assert h.vehicle.position.north_m == pytest.approx(5.0, abs=0.05)
    gpi = [m for m in h.received if m.get_type() == "GLOBAL_POSITION_INT"][-1]
    assert gpi.vx == pytest.approx(200, abs=2)
    h.run(5.5)
    p = h.vehicle.position
    assert (p.north_m, p.east_m, p.down_m) == pytest.approx((15.0, 0.0, -4.0), abs=1e-3)
    gpi = [m for m in h.received if m.get_type() == "GLOBAL_POSITION_INT"][-1]
    assert global_to_ned(DEFAULT_HOME, gpi.lat / 1e7, gpi.lon / 1e7, gpi.alt / 1000) == pytest.approx((15.0, 0.0, -4.0), abs=0.02)
    assert gpi.relative_alt == 4000
    # COMMAND_LONG reposition too (lat/lon degrees, AMSL)
    g = ned_to_global(DEFAULT_HOME, (15.0, 4.0, -4.0))
    assert acked(h.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, g.lat_deg, g.lon_deg, g.alt_m)) == 0
    h.run(2.5)
    assert h.vehicle.position.east_m == pytest.approx(4.0, abs=0.1)  # float32 degrees: ~5 cm resolution
    # land: descend 4 m at 1 m/s, disarm 2 s after touchdown, back to Hold
    assert acked(h.command(M.MAV_CMD_NAV_LAND)) == 0
    h.run(2.0)
    assert h.vehicle.landed_state == M.MAV_LANDED_STATE_LANDING
    h.run(4.5)
    assert h.vehicle.position.down_m == 0.0 and h.vehicle.armed is False
    assert h.vehicle.mode.name == "HOLD"
    statustexts = [m.text for m in h.received if m.get_type() == "STATUSTEXT"]
    assert "Disarmed (landed)" in statustexts


def test_offboard_position_setpoints_and_rtl():
    h = make()
    airborne(h)
    sp = h.gcs.set_position_target_local_ned_encode(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b110111111000, -5.0, 6.0, -3.0, 0, 0, 0, 0, 0, 0, 0, 0)
    h.send(sp)
    h.run(1.0)
    assert h.vehicle.kin.east == 0.0  # Hold ignores setpoints
    assert acked(h.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6)) == 0  # Offboard
    h.run(4.0)
    assert tuple(h.vehicle.position) == pytest.approx((-5.0, 6.0, -3.0))
    # global setpoint, relative altitude
    g = ned_to_global(DEFAULT_HOME, (-3.0, 6.0, 0.0))
    h.send(h.gcs.set_position_target_global_int_encode(0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0b110111111000,
                                                       round(g.lat_deg * 1e7), round(g.lon_deg * 1e7), 2.0, 0, 0, 0, 0, 0, 0, 0, 0))
    h.run(2.0)
    assert tuple(h.vehicle.position) == pytest.approx((-3.0, 6.0, -2.0), abs=0.01)
    assert acked(h.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)) == 0
    assert h.run_until(lambda: not h.vehicle.armed, timeout_s=60)
    assert tuple(h.vehicle.position) == pytest.approx((-5.0, 0.0, 0.0), abs=0.01)  # its spawn point


def test_ardupilot_flavour_modes_and_takeoff():
    h = make("ardupilot")
    hb = [m for m in h.received if m.get_type() == "HEARTBEAT"][-1]
    assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.custom_mode == 0  # STABILIZE
    assert acked(h.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == 0
    assert acked(h.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0)) == M.MAV_RESULT_FAILED  # needs GUIDED
    h.send(h.gcs.set_mode_encode(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4))
    assert h.vehicle.mode.name == "GUIDED"
    assert acked(h.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0)) == 0
    h.run(3.5)
    assert h.vehicle.position.down_m == pytest.approx(-3.0)
    assert h.vehicle.mode.name == "GUIDED"
    assert acked(h.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 9)) == 0  # LAND
    h.run(6.0)
    assert not h.vehicle.armed and h.vehicle.mode.name == "LAND"
    assert acked(h.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == M.MAV_RESULT_FAILED  # LAND is not armable ("Arm: LAND mode not armable", as ArduCopter SITL)
    assert acked(h.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 77)) == M.MAV_RESULT_DENIED
    names = [p.name for p in h.vehicle.params.specs]
    assert "WPNAV_SPEED" in names and "SYSID_THISMAV" in names


def test_other_system_ids_and_components_are_ignored():
    h = make(sysid=2)
    assert h.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target_system=3) is None
    assert h.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target_component=42) is None
    assert not h.vehicle.armed
    assert acked(h.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, target_component=0)) == 0
    assert h.vehicle.armed
    assert h.send(h.gcs.param_request_list_encode(3, 1)) == []


def test_garbage_and_truncated_packets_are_survived():
    h = make()
    rng = random.Random(5)
    for _ in range(200):
        h.feed(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))
    good = h.encode(h.gcs.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    for cut in range(1, len(good)):
        assert h.feed(good[:cut]) == []  # truncated: nothing executed
    assert not h.vehicle.armed
    corrupt = bytearray(good)
    corrupt[-1] ^= 0xFF
    assert h.feed(bytes(corrupt)) == []
    replies = h.feed(b"\x00garbage" + good)  # junk before a good packet in one datagram
    assert [m.get_type() for m in replies if m.get_type() == "COMMAND_ACK"] == ["COMMAND_ACK"]
    assert h.vehicle.armed
    h.feed(b"\xfd\xff" + bytes(10))  # a v2 header claiming 255 bytes
    assert acked(h.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)) == 0


def test_resent_command_long_is_executed_once():
    h = make(fail_prob=0.5, seed=3)
    airborne(h)
    fly_to_local(h, *STOCK[:2], -0.3)
    acks = [acked(h.command(M.MAV_CMD_DO_GRIPPER, 1, 1, confirmation=0))]
    for c in (1, 2, 3):
        acks.append(acked(h.command(M.MAV_CMD_DO_GRIPPER, 1, 1, confirmation=c)))
    assert len(set(acks)) == 1
    texts = [m.text for m in h.received if m.get_type() == "STATUSTEXT" and m.text.startswith("Gripper")]
    assert len(texts) == 1  # executed once
    # a fresh command (confirmation 0) executes again
    h.command(M.MAV_CMD_DO_GRIPPER, 1, 1)
    texts = [m.text for m in h.received if m.get_type() == "STATUSTEXT" and m.text.startswith("Gripper")]
    assert len(texts) == 2


def test_gripper_over_mavlink_grab_place_and_site_tunnel():
    site = Site(SLOTS, STOCK)
    h = make(site=site)
    airborne(h)
    fly_to_local(h, 0.0, 0.0, -0.1)
    assert acked(h.command(M.MAV_CMD_DO_GRIPPER, 1, M.GRIPPER_ACTION_GRAB)) == M.MAV_RESULT_DENIED  # not at stock
    fly_to_local(h, -8.0, 2.0, -0.2)
    assert acked(h.command(M.MAV_CMD_DO_GRIPPER, 1, M.GRIPPER_ACTION_GRAB)) == M.MAV_RESULT_ACCEPTED
    assert h.vehicle.holding_brick
    fly_to_local(h, 0.0, 1.0, -0.2)  # 0.1 m above brick 11's centre
    replies = h.send(h.gcs.command_long_encode(1, 1, M.MAV_CMD_DO_GRIPPER, 0, 1, M.GRIPPER_ACTION_RELEASE, 0, 0, 0, 0, 0))
    assert next(m for m in replies if m.get_type() == "COMMAND_ACK").result == M.MAV_RESULT_ACCEPTED
    tunnels = [m for m in replies if m.get_type() == "TUNNEL"]
    assert tunnels and tunnels[0].payload_type == SITE_STATE_PAYLOAD_TYPE and tunnels[0].target_system == 0
    assert decode_site_state(tunnels, site.brick_ids) == {11}
    assert site.placements[0].uav_id == 1
    # on request
    replies = h.send(h.gcs.tunnel_encode(1, 1, SITE_REQUEST_PAYLOAD_TYPE, 0, pad_payload(encode_site_request())))
    assert decode_site_state([m for m in replies if m.get_type() == "TUNNEL"], site.brick_ids) == {11}
    # and periodically (2 Hz)
    got = [m for m in h.run(5.0) if m.get_type() == "TUNNEL"]
    assert 8 <= len(got) <= 11 and decode_site_state(got, site.brick_ids) == {11}
    # release with nothing held
    assert acked(h.command(M.MAV_CMD_DO_GRIPPER, 1, M.GRIPPER_ACTION_RELEASE)) == M.MAV_RESULT_DENIED


def test_gripper_probabilities_over_mavlink_are_reproducible():
    def run(seed):
        h = make(fail_prob=0.3, seed=seed)
        airborne(h)
        fly_to_local(h, -8.0, 2.0, -0.3)
        results = []
        for _ in range(300):
            r = acked(h.command(M.MAV_CMD_DO_GRIPPER, 1, M.GRIPPER_ACTION_GRAB))
            results.append(r)
            if r == M.MAV_RESULT_ACCEPTED:
                h.vehicle.gripper.holding = False
        return results

    a = run(7)
    assert a == run(7) and a != run(8)
    assert 0.22 < a.count(M.MAV_RESULT_FAILED) / len(a) < 0.38


def test_param_protocol_px4():
    h = make()
    replies = h.send(h.gcs.param_request_list_encode(1, 1))
    values = {m.param_id: m for m in replies if m.get_type() == "PARAM_VALUE"}
    assert "MIS_TAKEOFF_ALT" in values and values["MIS_TAKEOFF_ALT"].param_value == pytest.approx(2.5)
    count = values["MIS_TAKEOFF_ALT"].param_count
    assert len(values) == count and sorted(m.param_index for m in values.values()) == list(range(count))
    r = h.send(h.gcs.param_request_read_encode(1, 1, b"MPC_XY_CRUISE", -1))
    assert r[0].param_id == "MPC_XY_CRUISE" and r[0].param_value == pytest.approx(2.0)
    r = h.send(h.gcs.param_request_read_encode(1, 1, b"", values["MIS_TAKEOFF_ALT"].param_index))
    assert r[0].param_id == "MIS_TAKEOFF_ALT"
    assert h.send(h.gcs.param_request_read_encode(1, 1, b"NO_SUCH_PARAM", -1)) == []
    r = h.send(h.gcs.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", 4.0, M.MAV_PARAM_TYPE_REAL32))
    assert r[0].param_id == "MIS_TAKEOFF_ALT" and r[0].param_value == pytest.approx(4.0)
    # integer parameters are bytewise encoded (PX4)
    sysid = values["MAV_SYS_ID"]
    import struct
    assert sysid.param_type == M.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", sysid.param_value))[0] == 1
    # the new takeoff altitude is used
    airborne(h, alt=4.0)
    assert h.vehicle.position.down_m == pytest.approx(-4.0)
    # speed parameter changes the kinematics
    h.send(h.gcs.param_set_encode(1, 1, b"MPC_XY_CRUISE", 5.0, M.MAV_PARAM_TYPE_REAL32))
    assert h.vehicle.kin.horizontal_speed_m_s == 5.0


def _upload(h: VehicleHarness, items: list) -> list:
    replies = h.send(h.gcs.mission_count_encode(1, 1, len(items), 0))
    for _ in range(len(items) + 1):
        req = next((m for m in replies if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK")), None)
        assert req is not None, replies
        if req.get_type() == "MISSION_ACK":
            return replies
        replies = h.send(items[req.seq])
    return replies


def _wp(h, seq, n, e, alt, cmd=M.MAV_CMD_NAV_WAYPOINT, p1=0.0):
    g = ned_to_global(DEFAULT_HOME, (n, e, 0.0))
    return h.gcs.mission_item_int_encode(1, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, cmd, 0, 1, p1, 0, 0, math.nan,
                                         round(g.lat_deg * 1e7), round(g.lon_deg * 1e7), alt, 0)


def test_mission_upload_download_and_execution():
    h = make()
    items = [_wp(h, 0, -5, 0, 3.0, M.MAV_CMD_NAV_TAKEOFF), _wp(h, 1, 5, 0, 3.0, p1=2.0), _wp(h, 2, 5, 5, 2.0),
             h.gcs.mission_item_int_encode(1, 1, 3, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 1, 4.0, -1, 0, 0, 0, 0, 0),
             _wp(h, 4, -5, 5, 2.0), _wp(h, 5, 0, 0, 0.0, M.MAV_CMD_NAV_LAND)]
    replies = _upload(h, items)
    ack = next(m for m in replies if m.get_type() == "MISSION_ACK")
    assert ack.type == M.MAV_MISSION_ACCEPTED and len(h.vehicle.mission.items) == 6
    # download
    r = h.send(h.gcs.mission_request_list_encode(1, 1, 0))
    assert r[0].get_type() == "MISSION_COUNT" and r[0].count == 6
    r = h.send(h.gcs.mission_request_int_encode(1, 1, 2, 0))
    assert r[0].get_type() == "MISSION_ITEM_INT" and r[0].seq == 2 and r[0].z == 2.0 and r[0].x == items[2].x
    r = h.send(h.gcs.mission_request_encode(1, 1, 2, 0))  # legacy float item
    assert r[0].get_type() == "MISSION_ITEM" and r[0].x == pytest.approx(items[2].x / 1e7)
    assert h.send(h.gcs.mission_request_int_encode(1, 1, 9, 0))[0].type == M.MAV_MISSION_INVALID_SEQUENCE
    # execution
    assert acked(h.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == 0
    assert acked(h.command(M.MAV_CMD_MISSION_START, 0, 5)) == 0
    assert h.vehicle.mode.name == "MISSION"
    assert h.run_until(lambda: h.vehicle.mission_state == M.MISSION_STATE_COMPLETE, timeout_s=200)
    reached = [m.seq for m in h.received if m.get_type() == "MISSION_ITEM_REACHED"]
    assert reached == [0, 1, 2, 3, 4, 5]
    assert h.vehicle.kin.horizontal_speed_m_s == 2.0 and h.vehicle.kin.speed_override_m_s == 4.0
    h.run(3.0)
    assert not h.vehicle.armed and tuple(h.vehicle.position) == pytest.approx((0, 0, 0), abs=0.01)
    cur = [m for m in h.received if m.get_type() == "MISSION_CURRENT"][-1]
    assert cur.mission_state == M.MISSION_STATE_COMPLETE and cur.total == 6
    # clear
    r = h.send(h.gcs.mission_clear_all_encode(1, 1, 0))
    assert r[0].type == M.MAV_MISSION_ACCEPTED and h.vehicle.mission.items == []
    assert acked(h.command(M.MAV_CMD_MISSION_START)) == M.MAV_RESULT_DENIED


def test_mission_upload_rerequests_lost_items():
    h = make()
    replies = h.send(h.gcs.mission_count_encode(1, 1, 2, 0))
    assert replies[0].get_type() == "MISSION_REQUEST_INT" and replies[0].seq == 0
    got = h.run(1.5)  # timeout 1 s (wall) at speedup 1
    assert any(m.get_type() == "MISSION_REQUEST_INT" and m.seq == 0 for m in got)
    _upload(h, [_wp(h, 0, 0, 0, 2), _wp(h, 1, 1, 1, 2)])
    assert len(h.vehicle.mission.items) == 2


def test_mission_mode_via_set_mode_px4():
    h = make()
    airborne(h)
    assert acked(h.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 4)) == M.MAV_RESULT_DENIED  # no mission
    _upload(h, [_wp(h, 0, -5, 3, 2.5)])
    assert acked(h.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 4)) == 0
    assert h.run_until(lambda: h.vehicle.mission_state == M.MISSION_STATE_COMPLETE, timeout_s=30)
    assert [m.seq for m in h.received if m.get_type() == "MISSION_ITEM_REACHED"] == [0]


# ------------------------------------------------------------------------- faults ---
def test_crash_and_outage_silence():
    h = make(crash_at_s=20.0, outages=((5.0, 4.0),))
    assert h.run(3.0)
    h.run(2.5)  # now 6.5: inside the outage
    assert h.run(2.0) == []
    assert h.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) is None and not h.vehicle.armed
    got = h.run(2.0)  # outage ends at 9
    assert any(m.get_type() == "HEARTBEAT" for m in got)
    assert acked(h.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == 0
    h.run(12.0)
    assert h.vehicle.crashed and not h.vehicle.armed
    assert h.run(30.0) == [] and h.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) is None
    assert h.vehicle.next_deadline() == math.inf
    # programmatic outage
    h2 = make()
    h2.vehicle.start_outage(h2.now, 3.0)
    assert h2.run(2.9) == []
    assert h2.run(1.0)


def test_crash_loses_held_brick():
    site = Site(SLOTS, STOCK)
    h = make(site=site)
    airborne(h)
    fly_to_local(h, -8.0, 2.0, -0.2)
    assert acked(h.command(M.MAV_CMD_DO_GRIPPER, 1, 1)) == 0
    h.vehicle.crash(h.now)
    assert site.dropped_bricks == 1 and not h.vehicle.holding_brick
    assert h.vehicle.position.down_m == 0.0


def test_inject_failure():
    h0 = make()  # without signing, fault injection over MAVLink needs the explicit opt-in
    airborne(h0)
    assert acked(h0.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SYSTEM_MOTOR, M.FAILURE_TYPE_OFF)) == M.MAV_RESULT_DENIED
    assert not h0.vehicle.crashed and h0.vehicle.refused["INJECT_FAILURE"] == 1
    h = make(allow_fault_injection=True)
    airborne(h)
    assert acked(h.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SENSOR_BARO, M.FAILURE_TYPE_OFF)) == M.MAV_RESULT_UNSUPPORTED  # (GPS: tests/test_mock_failures.py)
    assert acked(h.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL, M.FAILURE_TYPE_SLOW)) == M.MAV_RESULT_UNSUPPORTED
    assert acked(h.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL, M.FAILURE_TYPE_OFF)) == M.MAV_RESULT_ACCEPTED
    assert h.run(10.0) == [] and h.vehicle.armed and not h.vehicle.crashed  # silent but flying
    h2 = make(allow_fault_injection=True)
    airborne(h2)
    assert acked(h2.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SYSTEM_MOTOR, M.FAILURE_TYPE_OFF, 0)) == 0
    assert h2.vehicle.crashed and h2.run(5.0) == []
    h3 = make(allow_fault_injection=True)
    h3.send(h3.gcs.param_set_encode(1, 1, b"SYS_FAILURE_EN", 0.0, M.MAV_PARAM_TYPE_REAL32))
    assert acked(h3.command(M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SYSTEM_MOTOR, M.FAILURE_TYPE_OFF)) == M.MAV_RESULT_DENIED


def test_packet_loss_is_seeded():
    def count(seed):
        h = make(packet_loss_pct=30.0, seed=seed)
        return [m.get_type() for m in h.run(20.0)]

    a = count(1)
    full = make().run(20.0)
    assert a == count(1)
    assert 0.6 < len(a) / len(full) < 0.8


def test_config_errors_are_clear():
    with pytest.raises(ConfigError, match="autopilot must be one of px4, ardupilot"):
        VehicleConfig(1, autopilot="inav")
    with pytest.raises(ConfigError, match="system id"):
        VehicleConfig(0)
    with pytest.raises(ConfigError, match="percentage"):
        VehicleConfig(1, packet_loss_pct=120)

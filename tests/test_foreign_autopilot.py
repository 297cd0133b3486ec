"""A foreign autopilot (MAVSDK's server plugins, tests/autopilots/mavsdk_server.py).

The first tests probe it with plain pymavlink, not with skymason's adapters: they describe how
this autopilot behaves (what it answers, when it refuses) and are the reference the adapters
are to cope with. The last two fly a whole mission on it with each of skymason's backends and
record how that ends today.
"""

from __future__ import annotations

import asyncio
import math
import os
import socket
import struct
import threading
import time
from collections.abc import Callable
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as M

from tests.autopilots.mavsdk_server import (
    DEFAULT_HOME,
    DEFAULT_PARAMS,
    GRASP_NAME,
    ServerFleet,
    lla_to_ned,
    ned_to_lla,
)

PX4_AUTO = 4
PX4_SUB = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6}
PX4_HOLD_CUSTOM_MODE = (PX4_AUTO << 16) | (PX4_SUB["LOITER"] << 24)


# -- a plain pymavlink ground station (blocking UDP, no skymason code) -------------------------------
class Gcs:
    """Listens on an autopilot's ground-station port, like a GCS on 14540 for PX4 SITL."""

    def __init__(self, port: int, target: int) -> None:
        self.target = target
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.02)
        self.mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.peer: tuple[str, int] | None = None
        self.latest: dict[str, Any] = {}
        self.log: list[tuple[float, Any]] = []  # (wall time, message)

    def close(self) -> None:
        self.sock.close()

    def pump(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                data = b""
            if data:
                self.peer = addr
                for m in self.mav.parse_buffer(data) or []:
                    if m.get_srcSystem() != self.target:
                        continue
                    self.latest[m.get_type()] = m
                    self.log.append((time.monotonic(), m))
            if time.monotonic() >= end:
                return

    def wait(self, pred: Callable[[], bool], timeout: float, what: str) -> None:
        end = time.monotonic() + timeout
        while not pred():
            assert time.monotonic() < end, f"timed out after {timeout} s waiting for {what}"
            self.pump(0.02)

    def since(self, t: float, mtype: str) -> list[Any]:
        return [m for (tw, m) in self.log if tw >= t and m.get_type() == mtype]

    def send(self, msg: Any) -> None:
        if self.peer is None:
            self.wait(lambda: self.peer is not None, 5.0, "a first packet from the autopilot")
        self.sock.sendto(msg.pack(self.mav), self.peer)

    def command(self, cmd: int, *params: float, use_int: bool = False, frame: int = M.MAV_FRAME_GLOBAL,
                x: int = 0, y: int = 0, timeout: float = 1.0) -> int | None:
        """Send a command once; its MAV_RESULT, or None if no COMMAND_ACK came."""
        p = list(params) + [0.0] * (7 - len(params))
        if use_int:
            msg = self.mav.command_int_encode(self.target, 1, frame, cmd, 0, 0, p[0], p[1], p[2], p[3], x, y, p[6])
        else:
            msg = self.mav.command_long_encode(self.target, 1, cmd, 0, *p)
        t = time.monotonic()
        self.send(msg)
        end = t + timeout
        while time.monotonic() < end:
            self.pump(0.02)
            acks = [a for a in self.since(t, "COMMAND_ACK") if a.command == cmd]
            if acks:
                return int(acks[0].result)
        return None

    # -- telemetry helpers ---------------------------------------------------------------------
    def ned(self, home=DEFAULT_HOME) -> tuple[float, float, float]:
        g = self.latest["GLOBAL_POSITION_INT"]
        return lla_to_ned(home, g.lat / 1e7, g.lon / 1e7, g.alt / 1e3)

    def armed(self) -> bool:
        hb = self.latest.get("HEARTBEAT")
        return bool(hb and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    def heartbeat_after(self, t: float, timeout: float = 2.5) -> Any:
        """The first HEARTBEAT received after wall time ``t`` (MAVSDK sends them at 1 Hz wall)."""
        self.wait(lambda: self.since(t, "HEARTBEAT"), timeout, "a HEARTBEAT")
        return self.since(t, "HEARTBEAT")[0]

    def grasp_after_ack(self, cmd: int, timeout: float = 1.0) -> int:
        """The first GRASP value received after the last COMMAND_ACK of ``cmd``."""
        i = max(i for i, (_, m) in enumerate(self.log) if m.get_type() == "COMMAND_ACK" and m.command == cmd)

        def after() -> list[int]:
            return [m.value for _, m in self.log[i + 1:] if m.get_type() == "NAMED_VALUE_INT" and m.name == GRASP_NAME]

        self.wait(lambda: after(), timeout, "GRASP after the gripper's ACK")
        return after()[0]

    def grasp(self, since: float) -> list[int]:
        return [m.value for m in self.since(since, "NAMED_VALUE_INT") if m.name == GRASP_NAME]


@pytest.fixture(scope="module", autouse=True)
def _threads_at_start() -> int:
    """How many threads the process had when this file's first test started."""
    return len(os.listdir("/proc/self/task"))


@pytest.fixture
def foreign():
    """Factory: ``fleet, gcs = foreign(n=1, **ServerFleet options)``; a GCS on UAV 1's port.
    Everything is closed at teardown, and no autopilot thread may be left."""
    made: list[tuple[ServerFleet, list[Gcs]]] = []

    def factory(n: int = 1, *, gcs: bool = True, **kw: Any):
        fleet = ServerFleet(n, **kw).start()
        g = [Gcs(ap.gcs_address[1], ap.system_id) for ap in fleet] if gcs else []
        made.append((fleet, g))
        if gcs:
            g[0].wait(lambda: "GLOBAL_POSITION_INT" in g[0].latest, 5.0, "telemetry")
        return fleet, (g[0] if len(g) == 1 else g)

    yield factory
    for fleet, gs in made:
        for g in gs:
            g.close()
        fleet.close()
    assert not [t for t in threading.enumerate() if t.name.startswith("server-autopilot")]


def arm_and_take_off(fleet: ServerFleet, gcs: Gcs, alt_amsl: float = math.nan) -> None:
    gcs.wait(lambda: fleet.now_s() > 2.2, 10.0, "the end of the pre-arm checks")
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, alt_amsl) == M.MAV_RESULT_ACCEPTED
    gcs.wait(lambda: abs(gcs.ned()[2] + DEFAULT_PARAMS["MIS_TAKEOFF_ALT"]) < 0.02, 15.0, "the take-off altitude")


# -- identity and telemetry -------------------------------------------------------------------------
def test_heartbeat_and_telemetry_identity(foreign):
    fleet, gcs = foreign(1, speedup=5)
    gcs.wait(lambda: "HEARTBEAT" in gcs.latest and "AUTOPILOT_VERSION" in gcs.latest, 5.0, "HEARTBEAT")
    hb = gcs.latest["HEARTBEAT"]
    # MAVSDK 4.1 offers no way to set the HEARTBEAT autopilot field of a server component: GENERIC
    assert hb.autopilot == M.MAV_AUTOPILOT_GENERIC
    assert hb.type == M.MAV_TYPE_QUADROTOR  # set through libcmavsdk's mavsdk_configuration_set_mav_type
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert hb.system_status == M.MAV_STATE_UNINIT  # MAVSDK never changes it
    assert hb.base_mode == M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and hb.custom_mode == PX4_HOLD_CUSTOM_MODE  # PX4 Hold
    gcs.pump(1.0)
    for t in ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "HOME_POSITION", "BATTERY_STATUS", "SYS_STATUS",
              "EXTENDED_SYS_STATE", "GPS_RAW_INT", "NAMED_VALUE_INT"):
        assert t in gcs.latest, t
    t0 = time.monotonic()
    gcs.pump(1.0)  # 5 sim seconds
    assert len(gcs.since(t0, "GLOBAL_POSITION_INT")) >= 10 * 5 * 0.8  # >= 10 Hz of sim time
    g = gcs.latest["GLOBAL_POSITION_INT"]
    assert (g.lat, g.lon, g.alt, g.relative_alt) == (473977420, 85455940, 488000, 0)


def test_home_position_and_the_mavsdk_altitude_bug(foreign):
    """MAVSDK 4.1's TelemetryServer packs HOME_POSITION.altitude as ``alt_m * 1E-3`` (not 1E3):
    a 488 m home reads 0 mm. The harness compensates by default; ``mavsdk_home_altitude_bug``
    shows MAVSDK's own output."""
    (_, bugged), (_, right) = foreign(1, speedup=5, mavsdk_home_altitude_bug=True), foreign(1, speedup=5)
    for gcs, altitude in ((bugged, 0), (right, 488000)):
        t = time.monotonic()
        assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION) == M.MAV_RESULT_ACCEPTED
        gcs.wait(lambda: gcs.since(t, "HOME_POSITION"), 2.0, "HOME_POSITION")
        h = gcs.since(t, "HOME_POSITION")[0]
        assert (h.latitude, h.longitude, h.altitude) == (473977420, 85455940, altitude)
        assert gcs.latest["GLOBAL_POSITION_INT"].alt == 488000  # the position stream is right either way
    gcs = bugged
    # SET_MESSAGE_INTERVAL: ACCEPTED by the TelemetryServer, which does not change any rate
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 1e6) == M.MAV_RESULT_ACCEPTED
    # REQUEST_MESSAGE of anything but HOME_POSITION / AUTOPILOT_VERSION / PROTOCOL_VERSION: silence
    assert gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_BATTERY_STATUS, timeout=0.5) is None


# -- arming ---------------------------------------------------------------------------------------------
def test_arming_refused_during_prearm_then_accepted(foreign):
    fleet, gcs = foreign(1, speedup=1)
    t_early = fleet.now_s()
    assert t_early < 1.0
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_TEMPORARILY_REJECTED
    # PX4's force-arm (param2 = 21196) skips the pre-arm checks: MAVSDK's force_armable
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196) == M.MAV_RESULT_ACCEPTED
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_ACCEPTED
    assert fleet.now_s() < 2.0
    gcs.wait(lambda: fleet.now_s() > 2.1, 5.0, "the end of the pre-arm checks")
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    gcs.wait(gcs.armed, 2.0, "the armed flag in the HEARTBEAT")
    # arming as COMMAND_INT: MAVSDK only takes COMMAND_LONG; the harness answers UNSUPPORTED
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, use_int=True) == M.MAV_RESULT_UNSUPPORTED
    arms = [(e.detail["arm"], e.detail["result"]) for e in fleet[1].events_of("arm")]
    assert arms == [(True, "COMMAND_DENIED"), (True, "SUCCESS"), (False, "SUCCESS"), (True, "SUCCESS")]


def test_armed_on_the_ground_without_take_off_disarms_after_com_disarm_prflt(foreign):
    fleet, gcs = foreign(1, speedup=10)
    gcs.wait(lambda: fleet.now_s() > 2.2, 5.0, "pre-arm")
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    t_arm = fleet.now_s()
    gcs.wait(gcs.armed, 2.0, "armed")
    gcs.wait(lambda: not gcs.armed(), 3.0, "the auto-disarm")
    assert fleet.now_s() - t_arm >= DEFAULT_PARAMS["COM_DISARM_PRFLT"]


# -- modes ----------------------------------------------------------------------------------------------
def test_flight_modes_refused_and_accepted_by_the_action_server(foreign):
    fleet, gcs = foreign(1, speedup=5)
    mode = lambda main, sub=0: gcs.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)  # noqa: E731
    # MAVSDK 4.1's ActionServer never allows Hold (AUTO.LOITER), Position or Altitude: its
    # DO_SET_MODE switch has no case for them (can_auto_loiter_mode is ignored); Offboard needs
    # can_guided_mode, which a vehicle without setpoints does not give
    assert mode(PX4_AUTO, PX4_SUB["LOITER"]) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert mode(3) == M.MAV_RESULT_TEMPORARILY_REJECTED  # POSCTL
    assert mode(2) == M.MAV_RESULT_TEMPORARILY_REJECTED  # ALTCTL
    assert mode(6) == M.MAV_RESULT_TEMPORARILY_REJECTED  # OFFBOARD
    # a base mode without the custom-mode flag (ArduPilot GUIDED style): UNSUPPORTED
    assert gcs.command(M.MAV_CMD_DO_SET_MODE, 0, 4) == M.MAV_RESULT_UNSUPPORTED
    assert gcs.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3, use_int=True) == M.MAV_RESULT_UNSUPPORTED
    # allowed even disarmed: Mission, RTL, Land, Takeoff, Manual, Stabilized
    for main, sub in ((PX4_AUTO, PX4_SUB["MISSION"]), (PX4_AUTO, PX4_SUB["RTL"]), (PX4_AUTO, PX4_SUB["LAND"]),
                      (PX4_AUTO, PX4_SUB["TAKEOFF"]), (7, 0), (1, 0)):
        assert mode(main, sub) == M.MAV_RESULT_ACCEPTED, (main, sub)
    assert gcs.heartbeat_after(time.monotonic()).custom_mode == 1 << 16  # MANUAL
    # still refused once armed
    gcs.wait(lambda: fleet.now_s() > 2.2, 5.0, "pre-arm")
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert mode(PX4_AUTO, PX4_SUB["LOITER"]) == M.MAV_RESULT_TEMPORARILY_REJECTED


# -- take-off, parameters, reposition, RTL --------------------------------------------------------------
def test_take_off_climbs_to_mis_takeoff_alt_and_repositions(foreign):
    fleet, gcs = foreign(1, speedup=10)
    home = DEFAULT_HOME
    # the parameter protocol is MAVSDK's ParamServer
    gcs.send(gcs.mav.param_request_read_encode(1, 1, b"MIS_TAKEOFF_ALT", -1))
    gcs.wait(lambda: "PARAM_VALUE" in gcs.latest, 2.0, "PARAM_VALUE")
    assert gcs.latest["PARAM_VALUE"].param_value == pytest.approx(2.5)
    # DO_REPOSITION on the ground: refused
    lat, lon, alt = ned_to_lla(home, 6.0, 8.0, -4.0)
    repo = dict(use_int=True, frame=M.MAV_FRAME_GLOBAL, x=round(lat * 1e7), y=round(lon * 1e7))
    assert gcs.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, 0, 0, alt, **repo) == M.MAV_RESULT_TEMPORARILY_REJECTED
    # take-off to 1.5 m above home: PX4 (and this autopilot) climbs to MIS_TAKEOFF_ALT = 2.5 m instead
    arm_and_take_off(fleet, gcs, home.alt_m + 1.5)
    gcs.pump(0.3)
    assert gcs.ned()[2] == pytest.approx(-2.5, abs=0.01)
    assert gcs.heartbeat_after(time.monotonic()).custom_mode == PX4_HOLD_CUSTOM_MODE  # Hold after the take-off
    # a second NAV_TAKEOFF in the air: MAVSDK's ActionServer answers UNSUPPORTED (allow_takeoff off)
    assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, home.alt_m + 5) == M.MAV_RESULT_UNSUPPORTED
    # DO_REPOSITION without the CHANGE_MODE flag: UNSUPPORTED (PX4's rule); with it: flown
    assert gcs.command(M.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.nan, 0, 0, alt, **repo) == M.MAV_RESULT_UNSUPPORTED
    t0 = fleet.now_s()
    assert gcs.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, 0, 0, alt, **repo) == M.MAV_RESULT_ACCEPTED
    gcs.wait(lambda: math.dist(gcs.ned(), (6.0, 8.0, -4.0)) < 0.03, 10.0, "the reposition target")
    assert fleet.now_s() - t0 >= 10.0 / DEFAULT_PARAMS["MPC_XY_CRUISE"] - 0.2  # 10 m at 3 m/s
    # PARAM_SET MPC_XY_CRUISE changes the cruise speed at once; COMMAND_LONG form of DO_REPOSITION
    gcs.send(gcs.mav.param_set_encode(1, 1, b"MPC_XY_CRUISE", 6.0, M.MAV_PARAM_TYPE_REAL32))
    gcs.wait(lambda: fleet[1].params["MPC_XY_CRUISE"] == 6.0, 2.0, "the parameter change")
    lat2, lon2, alt2 = ned_to_lla(home, -6.0, 8.0, -3.0)
    t0 = fleet.now_s()
    assert gcs.command(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.nan, lat2, lon2, alt2) == M.MAV_RESULT_ACCEPTED
    # COMMAND_LONG carries latitude and longitude as float32: decimetres off (why PX4 wants COMMAND_INT)
    f32 = lambda v: struct.unpack("f", struct.pack("f", v))[0]  # noqa: E731
    there = lla_to_ned(home, f32(lat2), f32(lon2), f32(alt2))
    assert math.dist(there, (-6.0, 8.0, -3.0)) > 0.05
    gcs.wait(lambda: math.dist(gcs.ned(), there) < 0.03, 10.0, "the second target")
    assert fleet.now_s() - t0 < 12.0 / 6.0 + 1.0
    # RTL: climbs to RTL_RETURN_ALT, flies home, lands, disarms by itself
    assert gcs.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_ACCEPTED
    gcs.wait(lambda: not gcs.armed(), 15.0, "landing and auto-disarm at home")
    assert math.dist(gcs.ned(), (0.0, 0.0, 0.0)) < 0.03
    phases = [e.detail["phase"] for e in fleet[1].events_of("phase")]
    assert phases[-4:] == ["rtl_climb", "rtl_return", "rtl_land", "ground"]


def test_take_off_request_while_disarmed_waits_for_the_arming(foreign):
    fleet, gcs = foreign(1, speedup=10)
    gcs.wait(lambda: fleet.now_s() > 2.2, 5.0, "pre-arm")
    # PX4: NAV_TAKEOFF when disarmed switches to Takeoff mode; arming then takes off
    assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == M.MAV_RESULT_ACCEPTED
    gcs.pump(0.3)
    assert gcs.ned()[2] == 0.0
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    gcs.wait(lambda: abs(gcs.ned()[2] + 2.5) < 0.02, 10.0, "the take-off")
    # disarming in the air is refused unless forced
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert gcs.command(M.MAV_CMD_NAV_LAND) == M.MAV_RESULT_ACCEPTED
    gcs.wait(lambda: not gcs.armed(), 15.0, "the landing and auto-disarm")


# -- gripper and grasp sensor --------------------------------------------------------------------------
def test_gripper_always_accepted_grasp_sensor_tells_the_truth(foreign):
    fleet, gcs = foreign(1, speedup=10, fail_prob=0.0)
    ap = fleet[1]
    t = time.monotonic()
    gcs.pump(0.5)  # 5 sim s: GRASP at 2 Hz
    assert 8 <= len(gcs.grasp(t)) <= 14 and set(gcs.grasp(t)) == {0}
    # on the ground = at the stock height (0 m above home): the grab gets a brick
    t = time.monotonic()
    assert gcs.command(M.MAV_CMD_DO_GRIPPER, 1, M.GRIPPER_ACTION_GRAB) == M.MAV_RESULT_ACCEPTED
    assert gcs.grasp_after_ack(M.MAV_CMD_DO_GRIPPER) == 1  # sent right after the action
    assert gcs.command(M.MAV_CMD_DO_GRIPPER, 1, M.GRIPPER_ACTION_RELEASE) == M.MAV_RESULT_ACCEPTED
    assert gcs.grasp_after_ack(M.MAV_CMD_DO_GRIPPER) == 0
    assert ap.releases[-1][3] is True
    # in the air, far from the stock: ACCEPTED all the same, and nothing held
    arm_and_take_off(fleet, gcs)
    assert gcs.command(M.MAV_CMD_DO_GRIPPER, 1, M.GRIPPER_ACTION_GRAB) == M.MAV_RESULT_ACCEPTED
    assert gcs.grasp_after_ack(M.MAV_CMD_DO_GRIPPER) == 0
    assert ap.snapshot().gripper_closed and not ap.snapshot().holding
    assert gcs.command(M.MAV_CMD_DO_GRIPPER, 1, 7) == M.MAV_RESULT_DENIED  # no such gripper action


def test_grasp_follows_the_harness_draw(foreign):
    fleet, gcs = foreign(1, speedup=10, fail_prob=1.0)
    assert gcs.command(M.MAV_CMD_DO_GRIPPER, 1, M.GRIPPER_ACTION_GRAB) == M.MAV_RESULT_ACCEPTED
    assert gcs.grasp_after_ack(M.MAV_CMD_DO_GRIPPER) == 0
    assert fleet[1].events_of("grab")[-1].detail == {"near_stock": True, "got": False, "holding": False, "height_m": 0.0}


# -- what the autopilot does not speak ------------------------------------------------------------------
def test_unknown_commands_unsupported_and_site_protocol_ignored(foreign):
    from skymason.vehicles.site_protocol import SITE_REQUEST_PAYLOAD_TYPE

    fleet, gcs = foreign(1, speedup=5)
    assert gcs.command(M.MAV_CMD_DO_SET_SERVO, 9, 1500) == M.MAV_RESULT_UNSUPPORTED
    assert gcs.command(M.MAV_CMD_DO_CHANGE_SPEED, 1, 2.0, -1) == M.MAV_RESULT_UNSUPPORTED
    assert gcs.command(M.MAV_CMD_NAV_TAKEOFF, use_int=True) == M.MAV_RESULT_UNSUPPORTED  # only COMMAND_LONG
    # a command for another component: not answered
    msg = gcs.mav.command_long_encode(1, 154, M.MAV_CMD_DO_SET_SERVO, 0, 9, 1500, 0, 0, 0, 0, 0)
    t = time.monotonic()
    gcs.send(msg)
    gcs.pump(0.4)
    assert not gcs.since(t, "COMMAND_ACK")
    # the TUNNEL site protocol is skymason's own: ignored
    t = time.monotonic()
    gcs.send(gcs.mav.tunnel_encode(1, 1, SITE_REQUEST_PAYLOAD_TYPE, 0, [0] * 128))
    gcs.pump(0.5)
    assert not gcs.since(t, "TUNNEL")


# -- the mission protocol (MissionRawServer) ---------------------------------------------------------
def test_mission_upload_and_flight(foreign):
    fleet, gcs = foreign(1, speedup=10)
    home = DEFAULT_HOME
    wps = [(4.0, 0.0, -3.0), (4.0, 4.0, -3.0)]
    items = []
    for seq, (n, e, d) in enumerate(wps):
        lat, lon, _ = ned_to_lla(home, n, e, d)
        items.append(gcs.mav.mission_item_int_encode(1, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT,
                                                     0, 1, 0, 0, 0, math.nan, round(lat * 1e7), round(lon * 1e7), -d))
    gcs.send(gcs.mav.mission_count_encode(1, 1, len(items), M.MAV_MISSION_TYPE_MISSION))
    sent = set()
    end = time.monotonic() + 5.0
    while "MISSION_ACK" not in gcs.latest:
        assert time.monotonic() < end, "mission upload"
        gcs.pump(0.02)
        for r in gcs.log[-20:]:
            m = r[1]
            if m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and (m.seq, r[0]) not in sent:
                sent.add((m.seq, r[0]))
                gcs.send(items[m.seq])
    assert gcs.latest["MISSION_ACK"].type == M.MAV_MISSION_ACCEPTED
    gcs.wait(lambda: len(fleet[1].mission_items) == 2, 2.0, "the mission in the autopilot")
    arm_and_take_off(fleet, gcs)
    assert gcs.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_AUTO, PX4_SUB["MISSION"]) == M.MAV_RESULT_ACCEPTED
    gcs.wait(lambda: "MISSION_ITEM_REACHED" in gcs.latest and gcs.latest["MISSION_ITEM_REACHED"].seq == 1, 10.0,
             "the last waypoint")
    gcs.wait(lambda: math.dist(gcs.ned(), wps[-1]) < 0.03, 1.0, "the position at the last waypoint")
    assert gcs.heartbeat_after(time.monotonic()).custom_mode == PX4_HOLD_CUSTOM_MODE  # Hold after the mission


def test_fleet_homes_ports_and_clean_shutdown():
    def native_threads() -> int:
        return len(os.listdir("/proc/self/task"))

    before = native_threads()
    with ServerFleet(3, speedup=5, spacing_m=6.0) as fleet:
        assert len(set(fleet.pymavlink_urls)) == 3
        assert all(u.startswith("udpin:127.0.0.1:") for u in fleet.pymavlink_urls)
        assert [u.replace("udpin://", "udpin:") for u in fleet.mavsdk_urls] == fleet.pymavlink_urls
        assert all(ap.address[0] == "127.0.0.1" for ap in fleet)
        easts = [lla_to_ned(DEFAULT_HOME, *h)[1] for h in fleet.homes]
        assert easts == pytest.approx([0.0, 6.0, 12.0])
        assert native_threads() > before
    deadline = time.monotonic() + 2.0
    while native_threads() > before and time.monotonic() < deadline:
        time.sleep(0.05)
    assert native_threads() <= before
    assert not [t for t in threading.enumerate() if t.name.startswith("server-autopilot")]


# -- skymason's backends on it ----------------------------------------------------------------------------
SPEEDUP = 20.0


def _camera(fleet: ServerFleet, structure, site) -> Callable[[], set[int]]:
    """A construction observer that is not skymason's: it sees a brick on the wall where one of
    the foreign autopilots released a held brick nearest to the brick's pose, within 0.3 m (site frame)."""
    poses = {b.id: (b.pose.position.north_m, b.pose.position.east_m, b.pose.position.down_m) for b in structure.bricks}

    def seen() -> set[int]:
        out = set()
        for ap in fleet:
            for n_, e_, d_, held in list(ap.releases):
                p = lla_to_ned(site, *ned_to_lla(ap.home, n_, e_, d_))
                k = min(poses, key=lambda b: math.dist(p, poses[b]))
                if held and math.dist(p, poses[k]) <= 0.3:
                    out.add(k)
        return out

    return seen


async def _fly(backend: str, n: int = 2, *, home_bug: bool = False, grasp: str = "sensor",
               give_origin: bool = False, strategy: str = "centralized", camera: bool = False) -> list[str]:
    """A 7-brick wall, 2 UAVs with homes 5 m apart, p = 0.25. Returns what is wrong with the
    mission: it must complete, and physically so: every place_ok a release of a brick really
    held (GRASP), at a brick pose of one site frame (UAV 1's home, or the origin given)."""
    from skymason.mission.config import MissionConfig
    from skymason.mission.events import EventLog
    from skymason.mission.mavlink_backend import fly
    from tests.helpers import G, wall
    from skymason.vehicles.flight_profile import FlightProfile
    from skymason.vehicles.geo import GeoOrigin

    s = wall([(0, 0.0, [G, G, G, G]), (1, 0.0, [G, G, G])])
    log = EventLog()
    async with ServerFleet(n, speedup=SPEEDUP, fail_prob=0.25, seed=1, mavsdk_home_altitude_bug=home_bug) as fleet:
        urls = fleet.pymavlink_urls if backend == "mavlink" else fleet.mavsdk_urls
        site = fleet[1].home  # (lat, lon, alt): where the site is surveyed in these tests
        origin = GeoOrigin(*site) if give_origin else None
        source = None
        if camera:
            from skymason.vehicles.site_source import CallbackSiteSource

            seen = _camera(fleet, s, site)
            source = lambda v: CallbackSiteSource(seen, uav_id=v.uav_id, name="test camera")  # noqa: E731
        r = await asyncio.wait_for(fly(MissionConfig(structure=s, uavs=n, fail_prob=0.25, max_mission_s=150.0,
                                                     strategy=strategy), urls,
                                       backend=backend, speedup=SPEEDUP, log=log, origin=origin,
                                       profile=FlightProfile(grasp=grasp), site_source=source), timeout=60.0)
        releases = []  # (uav, position in the site frame, a brick was held)
        for ap in fleet:
            for n_, e_, d_, held in ap.releases:
                releases.append((ap.system_id, lla_to_ned(site, *ned_to_lla(ap.home, n_, e_, d_)), held))
    placed = [e for e in log if e["event"] == "place_ok"]
    if os.environ.get("SKYMASON_DEBUG_LOG"):
        for e in log:
            print(e)
    problems = []
    if not r.complete:
        problems.append(f"mission not complete: {r.end_reason}; first errors: "
                        f"{[e['reason'] for e in log if e['event'] == 'vehicle_error'][:3]}")
    if sorted(e["brick"] for e in placed) != sorted(b.id for b in s.bricks):
        problems.append(f"place_ok for bricks {sorted(e['brick'] for e in placed)}")
    poses = [(b.pose.position.north_m, b.pose.position.east_m, b.pose.position.down_m) for b in s.bricks]
    # (an empty gripper opened away from the wall is the adapters opening it before a grab: a
    # real gripper may be closed, PX4's is after boot)
    empty = [(u, tuple(round(v, 2) for v in p)) for u, p, held in releases
             if not held and min(math.dist(p, q) for q in poses) <= 0.3]
    if empty:
        problems.append(f"{len(empty)} releases with nothing held (a grab ACCEPTED without a brick, GRASP = 0), "
                        f"e.g. UAV {empty[0][0]} at {empty[0][1]}")
    off = [(u, tuple(round(v, 2) for v in p)) for u, p, held in releases
           if held and min(math.dist(p, q) for q in poses) > 0.3]
    dropped = sum(1 for e in log if e["event"] == "dropped")  # let go on purpose: the slot was filled
    if len(off) != dropped:
        problems.append(f"{len(off)} bricks released away from every brick pose of the site frame ({dropped} "
                        f"dropped on purpose), e.g. UAV {off[0][0]} at {off[0][1]}")
    return problems


@pytest.mark.asyncio
@pytest.mark.parametrize("backend", ["mavlink", "mavsdk"])
async def test_a_whole_mission_on_an_autopilot_we_did_not_write(backend):
    """Both backends build the wall on the MAVSDK-server autopilot: it says GENERIC, refuses
    Hold and early arming, climbs to MIS_TAKEOFF_ALT, ACKs every DO_GRIPPER; with the grasp
    sensor and one site frame (UAV 1's home), every brick is really held and lands in its slot."""
    assert await _fly(backend) == []


@pytest.mark.asyncio
@pytest.mark.parametrize("backend", ["mavlink", "mavsdk"])
async def test_a_surveyed_site_origin_makes_the_home_altitude_irrelevant(backend):
    """MAVSDK's server packs HOME_POSITION's altitude wrong (0 mm for 488 m). A site origin
    given to the mission (--origin, or the structure file's) is the frame: the mission builds."""
    assert await _fly(backend, home_bug=True, give_origin=True) == []


@pytest.mark.asyncio
@pytest.mark.parametrize("backend", ["mavlink", "mavsdk"])
async def test_the_communication_less_strategy_with_a_site_source_of_its_own(backend):
    """The foreign autopilot does not speak skymason's TUNNEL site protocol. A site source
    plugged in (here a test 'camera' that sees the bricks the autopilots released at their
    poses) lets the communication-less strategy build the wall on it."""
    assert await _fly(backend, strategy="decentralized", camera=True) == []


@pytest.mark.asyncio
@pytest.mark.parametrize("backend", ["mavlink", "mavsdk"])
async def test_no_site_source_is_a_set_up_error_naming_it(backend):
    """Without one, the mission refuses before any brick work, naming the missing source."""
    from skymason.mission.mavlink_backend import MissionSetupError

    with pytest.raises(MissionSetupError, match=r"UAV\(s\) 1, 2 gave no site state from their TUNNEL site protocol"):
        await _fly(backend, strategy="decentralized")


@pytest.mark.asyncio
async def test_the_ack_alone_is_blind_on_a_real_autopilot():
    """Why --grasp sensor: trusting the DO_GRIPPER ACK (--grasp ack, our mock's contract) on an
    autopilot whose ACK only says the actuator moved releases empty grippers over the slots."""
    problems = await _fly("mavlink", grasp="ack")
    assert any("releases with nothing held" in p for p in problems), problems


def test_nothing_left_running_after_the_missions(_threads_at_start):
    """Last in the file: the fleets and both backends have let go of every thread they started."""
    deadline = time.monotonic() + 3.0
    while len(os.listdir("/proc/self/task")) > _threads_at_start and time.monotonic() < deadline:
        time.sleep(0.05)
    names = sorted(t.name for t in threading.enumerate())
    assert len(os.listdir("/proc/self/task")) <= _threads_at_start, names
    assert not [n for n in names if n.startswith(("server-autopilot", "mavsdk"))], names

"""The mock measured against the firmware (issue 21, item 3): one command sequence, sent with
pymavlink to the mock's ArduPilot flavour and to one real ArduCopter SITL instance, and what a
client sees of each, fact by fact.

:func:`probe` is the sequence; it returns ``{fact name: value}``. :data:`FACTS` says, for every
fact, how the mock's value must compare with the firmware's (equal by default; a ratio band; a
subset; a deliberate difference, the mock's own value pinned). Each fact is its own test
(``test_against_sitl[fact:arm.early.result]``), so a failure names the fact that differs, with
both values; ``test_against_sitl[table]`` prints the whole table, ``[recorded]`` says when the
firmware's answers moved from :data:`RECORDED_SITL`. What the mock deliberately does
differently is in ``mock_autopilot/README.md``, "Differences from ArduCopter SITL".

The SITL binary is ``$SKYMASON_ARDUPILOT_SITL``, else ``../shared/ardupilot/bin/arducopter``
next to the repository (:class:`~skymason.mission.sitl.SitlFleet` starts it: one instance for the
module, speed-up 5, about 20 s of wall time); without it the SITL tests are skipped in one line.
``test_mock_matches_recorded_sitl`` runs without SITL: the mock against the recorded answers.
``python tests/test_mock_vs_sitl.py mock|sitl`` prints one side's facts as JSON (to record).
"""

from __future__ import annotations

import asyncio
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

REPO = Path(__file__).resolve().parent.parent
SITL_BIN = Path(os.environ.get("SKYMASON_ARDUPILOT_SITL") or REPO.parent / "shared" / "ardupilot" / "bin" / "arducopter")
SPEEDUP = 5.0
HOME = (47.397742, 8.545594, 488.0)


# ArduCopter mode numbers (ArduCopter/mode.h)
MODES = {"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9, "POSHOLD": 16, "BRAKE": 17}
MODE_NAMES = {v: k for k, v in MODES.items()}
RESULTS = {0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED", 5: "IN_PROGRESS",
           6: "CANCELLED", None: "no ACK"}

# parameters skymason or its clients read (skymason: WPNAV_SPEED, SYSID_THISMAV / MAV_SYSID in
# its messages; ground stations: the failsafes, the gripper, the speeds)
PARAMS = ("SYSID_THISMAV", "MAV_SYSID", "DISARM_DELAY", "GRIP_ENABLE", "GRIP_TYPE", "GRIP_GRAB", "GRIP_RELEASE",
          "GRIP_NEUTRAL", "GRIP_REGRAB", "WPNAV_SPEED", "WPNAV_SPEED_UP", "WPNAV_SPEED_DN", "WPNAV_RADIUS",
          "WPNAV_ACCEL", "RTL_ALT", "LAND_SPEED", "PILOT_TKOFF_ALT", "FS_GCS_ENABLE", "FS_GCS_TIMEOUT",
          "FS_THR_ENABLE", "FS_EKF_ACTION", "FS_EKF_THRESH", "FS_OPTIONS", "RC_FS_TIMEOUT", "ARMING_CHECK",
          "FRAME_CLASS", "FENCE_ENABLE", "FENCE_TYPE", "FENCE_ACTION", "FENCE_ALT_MAX", "FENCE_RADIUS",
          "BATT_FS_LOW_ACT", "BATT_FS_CRT_ACT", "BATT_LOW_VOLT", "BATT_CAPACITY", "RALLY_LIMIT_KM",
          "RALLY_INCL_HOME", "GUID_TIMEOUT", "SIM_SPEEDUP")
FLY_PARAMS = {"WPNAV_SPEED": 500.0, "WPNAV_SPEED_UP": 250.0, "WPNAV_SPEED_DN": 150.0, "LAND_SPEED": 50.0}
"""Set on both before flying (the mock's defaults are a construction site's), so the durations
compare the flight, not the configuration."""
CAPS = ("MISSION_FLOAT", "PARAM_FLOAT", "MISSION_INT", "COMMAND_INT", "PARAM_ENCODE_BYTEWISE", "SET_POSITION_TARGET_LOCAL_NED",
        "SET_POSITION_TARGET_GLOBAL_INT", "TERRAIN", "FLIGHT_TERMINATION", "MAVLINK2", "MISSION_FENCE", "MISSION_RALLY",
        "PARAM_ENCODE_C_CAST", "COMPASS_CALIBRATION", "FTP", "SET_ATTITUDE_TARGET", "COMPONENT_IMPLEMENTS_GIMBAL_MANAGER")
"""AUTOPILOT_VERSION capability bits compared (MAV_PROTOCOL_CAPABILITY_*)."""
UNKNOWN_COMMAND = 45000  # in no MAVLink dialect
UNKNOWN_MESSAGE = 12999  # not a message either sends


# ----------------------------------------------------------------------------- the client ---
class Client:
    """A blocking pymavlink client that keeps every STATUSTEXT and the latest of each message."""

    def __init__(self, url: str, speedup: float) -> None:
        self.m = mavutil.mavlink_connection(url, source_system=245, source_component=190, dialect="ardupilotmega")
        self.speedup = speedup
        self.texts: list[str] = []
        self.last: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self._gcs_hb = 0.0

    def close(self) -> None:
        self.m.close()

    def _one(self, timeout: float) -> Any:
        now = time.monotonic()
        if now - self._gcs_hb > 0.5:
            self._gcs_hb = now
            self.m.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        msg = self.m.recv_match(blocking=True, timeout=timeout)
        if msg is None or msg.get_srcSystem() != 1 or msg.get_srcComponent() != 1:
            return None
        t = msg.get_type()
        if t == "BAD_DATA":
            return None
        self.last[t] = msg
        self.counts[t] = self.counts.get(t, 0) + 1
        if t == "STATUSTEXT":
            self.texts.append(msg.text)
        return msg

    def wait(self, pred: Callable[[Any], bool], timeout_s: float) -> Any:
        """The first message for which ``pred`` holds within ``timeout_s`` wall seconds, or None."""
        end = time.monotonic() + timeout_s
        while (left := end - time.monotonic()) > 0:
            msg = self._one(min(left, 0.1))
            if msg is not None and pred(msg):
                return msg
        return None

    def pump(self, wall_s: float) -> None:
        self.wait(lambda m: False, wall_s)

    def command(self, cmd: int, *params: float, timeout_s: float = 3.0) -> str:
        """COMMAND_LONG ``cmd``; the ACK's result name ("no ACK" if none came)."""
        p = list(params) + [0.0] * (7 - len(params))
        for _ in range(2):
            self.m.mav.command_long_send(1, 1, cmd, 0, *p)
            ack = self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, timeout_s / 2)
            if ack is not None:
                return RESULTS.get(ack.result, str(ack.result))
        return RESULTS[None]

    def set_mode(self, name: str) -> tuple[str, str]:
        """DO_SET_MODE ``name``: the ACK's result and the mode the next heartbeats report."""
        result = self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MODES[name])
        return result, self.mode_now()

    def heartbeat(self, timeout_s: float = 3.0) -> Any:
        return self.wait(lambda m: m.get_type() == "HEARTBEAT", timeout_s)

    def mode_now(self) -> str:
        self.heartbeat()  # the next one, after what was just done
        hb = self.heartbeat()
        return MODE_NAMES.get(hb.custom_mode, str(hb.custom_mode)) if hb is not None else "no heartbeat"

    def armed(self) -> bool:
        hb = self.heartbeat()
        return bool(hb is not None and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    def request(self, msg_id: int, type_name: str) -> tuple[str, Any]:
        self.last.pop(type_name, None)
        result = self.command(M.MAV_CMD_REQUEST_MESSAGE, msg_id)
        msg = self.last.get(type_name) or self.wait(lambda m: m.get_type() == type_name, 2.0)
        return result, msg

    def params(self, names: tuple[str, ...]) -> dict[str, Any]:
        """PARAM_VALUE of each of ``names`` (None: the vehicle has no such parameter; it does
        not answer for it)."""
        got: dict[str, Any] = {}
        for _ in range(2):
            for name in names:
                if name not in got:
                    self.m.mav.param_request_read_send(1, 1, name.encode(), -1)
            end = time.monotonic() + 1.5
            while time.monotonic() < end and len(got) < len(names):
                pv = self.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id in names, end - time.monotonic())
                if pv is not None:
                    got[pv.param_id] = pv
        return {name: got.get(name) for name in names}

    def param_set(self, name: str, value: float, ptype: int) -> Any:
        for _ in range(3):
            self.m.mav.param_set_send(1, 1, name.encode(), value, ptype)
            pv = self.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, 1.0)
            if pv is not None:
                return pv
        return None

    def sim_s(self) -> float:
        """The vehicle's own clock (GLOBAL_POSITION_INT.time_boot_ms), seconds."""
        g = self.wait(lambda m: m.get_type() == "GLOBAL_POSITION_INT", 2.0)
        return g.time_boot_ms / 1000.0 if g is not None else math.nan


def _servo8(c: Client) -> int | None:
    """SERVO_OUTPUT_RAW (REQUEST_MESSAGE): output 8's PWM, the gripper's (gripper.parm: SERVO8_FUNCTION 28)."""
    _, msg = c.request(M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, "SERVO_OUTPUT_RAW")
    return None if msg is None else msg.servo8_raw


def _about(texts: list[str], *words: str) -> tuple[str, ...]:
    """The STATUSTEXTs that mention one of ``words`` (SITL's start-up chatter, EKF and GPS, left out)."""
    return tuple(t for t in texts if any(w in t for w in words))


def _texts_since(c: Client, n: int) -> list[str]:
    return c.texts[n:]


def _prearm_kind(texts: list[str]) -> str:
    """What the refusal's STATUSTEXT starts with ("PreArm:", "Arm:", or "none")."""
    for t in texts:
        for prefix in ("PreArm:", "Arm:"):
            if t.startswith(prefix):
                return prefix
    return "none"


def _mission_list(c: Client, mission_type: int = 0) -> dict[str, Any]:
    """A download (REQUEST_LIST, REQUEST_INT for each item, ACK): the count and item 0."""
    out: dict[str, Any] = {}
    c.m.mav.mission_request_list_send(1, 1, mission_type)
    cnt = c.wait(lambda m: m.get_type() == "MISSION_COUNT", 2.0)
    out["count"] = None if cnt is None else cnt.count
    if cnt is not None and cnt.count > 0:
        c.m.mav.mission_request_int_send(1, 1, 0, mission_type)
        item = c.wait(lambda m: m.get_type() == "MISSION_ITEM_INT" and m.seq == 0, 2.0)
        out["item0"] = None if item is None else item
        for seq in range(1, cnt.count):
            c.m.mav.mission_request_int_send(1, 1, seq, mission_type)
            c.wait(lambda m, seq=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == seq, 2.0)
    c.m.mav.mission_ack_send(1, 1, 0, mission_type)
    return out


def _distance_m(lat_e7: int, lon_e7: int, lat: float, lon: float) -> float:
    dn = (lat_e7 / 1e7 - lat) * 111_320.0
    de = (lon_e7 / 1e7 - lon) * 111_320.0 * math.cos(math.radians(lat))
    return math.hypot(dn, de)


def probe(url: str, *, speedup: float, home: tuple[float, float, float] = HOME, ready_timeout_s: float = 60.0,
          facts: dict[str, Any] | None = None) -> dict[str, Any]:
    """The command sequence; returns what a client saw, by fact name (see :data:`FACTS`), in
    ``facts`` if given (it holds what was seen so far if the sequence fails).

    Blocking (pymavlink); run it in a thread next to an in-process mock."""
    f: dict[str, Any] = {} if facts is None else facts
    c = Client(url, speedup)
    try:
        hb = c.heartbeat(10.0)
        assert hb is not None, f"no heartbeat on {url}"
        f["hb.autopilot"] = hb.autopilot
        f["hb.type"] = hb.type
        f["hb.mode.boot"] = MODE_NAMES.get(hb.custom_mode, str(hb.custom_mode))

        # -- arming before the EKF is ready (the first seconds after boot)
        n = len(c.texts)
        f["arm.early.result"] = c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        f["arm.early.armed"] = c.armed()
        c.pump(0.3)
        f["arm.early.text"] = _prearm_kind(_texts_since(c, n))
        if f["arm.early.result"] == "ACCEPTED":
            c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        n = len(c.texts)
        f["mode.early.GUIDED"] = c.set_mode("GUIDED")[0]  # (the ACK: SITL's heartbeat right after boot lags)
        c.pump(0.2)
        f["mode.early.GUIDED.text"] = next((t for t in c.texts[n:] if t.startswith("Mode change")), "none")
        c.set_mode("STABILIZE")

        # -- identity, streams, requests
        res, apv = c.request(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, "AUTOPILOT_VERSION")
        f["request.AUTOPILOT_VERSION"] = res
        caps = 0 if apv is None else apv.capabilities
        for bit in CAPS:
            f[f"caps.{bit}"] = bool(caps & getattr(M, f"MAV_PROTOCOL_CAPABILITY_{bit}"))
        f["version.major"] = None if apv is None else (apv.flight_sw_version >> 24) & 0xFF
        res, ess = c.request(M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, "EXTENDED_SYS_STATE")
        f["request.EXTENDED_SYS_STATE"] = res
        f["ess.ground.landed_state"] = None if ess is None else ess.landed_state
        f["ess.vtol_state"] = None if ess is None else ess.vtol_state
        n = len(c.texts)
        f["request.unknown_message"] = c.command(M.MAV_CMD_REQUEST_MESSAGE, UNKNOWN_MESSAGE)
        c.pump(0.2)
        f["request.unknown_message.texts"] = _about(c.texts[n:], "message", "mavlink id")
        f["command.unknown"] = c.command(UNKNOWN_COMMAND)
        f["interval.GLOBAL_POSITION_INT"] = c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 100_000)
        f["interval.EXTENDED_SYS_STATE"] = c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 200_000)
        n = len(c.texts)
        f["interval.unknown_message"] = c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, UNKNOWN_MESSAGE, 100_000)
        c.pump(0.2)
        f["interval.unknown_message.texts"] = _about(c.texts[n:], "message", "mavlink id")
        f["interval.LOCAL_POSITION_NED"] = c.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 100_000)
        c.wait(lambda m: m.get_type() == "GLOBAL_POSITION_INT", 2.0)
        t0, b0 = time.monotonic(), c.counts.get("GLOBAL_POSITION_INT", 0)
        g0 = c.last.get("GLOBAL_POSITION_INT")
        c.pump(1.0)
        g1 = c.last.get("GLOBAL_POSITION_INT")
        got = c.counts.get("GLOBAL_POSITION_INT", 0) - b0
        sim = (g1.time_boot_ms - g0.time_boot_ms) / 1000.0 if (g0 is not None and g1 is not None) else 0.0
        f["interval.GLOBAL_POSITION_INT.sim_hz"] = got / sim if sim > 0 else 0.0
        del t0

        # -- parameters
        values = c.params(PARAMS)
        for name in PARAMS:
            pv = values[name]
            f[f"param.{name}"] = None if pv is None else round(pv.param_value, 4)
            f[f"param.{name}.type"] = None if pv is None else pv.param_type

        # -- mission protocol with no mission uploaded
        lst = _mission_list(c)
        f["mission.count"] = lst["count"]
        item0 = lst.get("item0")
        f["mission.item0.command"] = None if item0 is None else item0.command
        f["mission.item0.frame"] = None if item0 is None else item0.frame
        f["mission.item0.is_home"] = None if item0 is None else _distance_m(item0.x, item0.y, home[0], home[1]) < 5.0
        n = len(c.texts)
        c.m.mav.mission_clear_all_send(1, 1, 0)
        ack = c.wait(lambda m: m.get_type() == "MISSION_ACK", 2.0)
        f["mission.clear.ack"] = None if ack is None else ack.type
        c.pump(0.2)
        f["mission.clear.texts"] = _about(c.texts[n:], "ission", "plan")
        f["mission.count.after_clear"] = _mission_list(c)["count"]
        n = len(c.texts)
        c.m.mav.mission_count_send(1, 1, 0, 0)
        ack = c.wait(lambda m: m.get_type() == "MISSION_ACK", 2.0)
        f["mission.upload_empty.ack"] = None if ack is None else ack.type
        c.pump(0.2)
        f["mission.upload_empty.texts"] = _about(c.texts[n:], "ission", "plan")
        f["fence.count"] = _mission_list(c, M.MAV_MISSION_TYPE_FENCE)["count"]
        f["rally.count"] = _mission_list(c, M.MAV_MISSION_TYPE_RALLY)["count"]

        # -- on the ground, disarmed
        n = len(c.texts)
        f["gripper.ground.grab"] = c.command(M.MAV_CMD_DO_GRIPPER, 1, M.GRIPPER_ACTION_GRAB)
        c.pump(0.5)  # (SITL's gripper servo moves over a few scheduler loops)
        f["gripper.ground.grab.servo8"] = _servo8(c)
        f["gripper.ground.release"] = c.command(M.MAV_CMD_DO_GRIPPER, 1, M.GRIPPER_ACTION_RELEASE)
        c.pump(0.5)
        f["gripper.ground.release.servo8"] = _servo8(c)
        f["gripper.ground.texts"] = tuple(t for t in c.texts[n:] if "ripper" in t)
        f["takeoff.disarmed"] = c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, 5.0)
        for name in ("LAND", "RTL", "BRAKE", "GUIDED"):
            f[f"mode.disarmed.{name}"] = c.set_mode(name)
        f["rtl.disarmed"] = c.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        f["mode.after_rtl.disarmed"] = c.mode_now()
        n = len(c.texts)
        f["arm.in_rtl"] = c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        c.pump(0.3)
        f["arm.in_rtl.text"] = _prearm_kind(c.texts[n:])

        # -- wait for the EKF: arm until accepted
        n = len(c.texts)
        end = time.monotonic() + ready_timeout_s
        arm = "no ACK"
        while time.monotonic() < end:
            if c.set_mode("GUIDED")[0] != "ACCEPTED":
                c.pump(1.0)
                continue
            arm = c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            if arm == "ACCEPTED":
                break
            c.pump(1.0)
        assert arm == "ACCEPTED", f"never armable: {c.texts[n:][-5:]}"
        f["arm.ready.result"] = arm
        # armed on the ground without a take-off: ArduCopter disarms after DISARM_DELAY (auto_disarm_check)
        s0 = c.sim_s()
        hb = c.wait(lambda m: m.get_type() == "HEARTBEAT" and not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, 15.0 / speedup)
        f["arm.idle_disarm_sim_s"] = None if hb is None else round(c.sim_s() - s0)
        c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        # armed, on the ground (SITL's DISARM_DELAY disarms 10 s later without a take-off)
        f["mode.armed_ground.BRAKE"] = c.set_mode("BRAKE")
        f["takeoff.not_guided"] = c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, 5.0)
        c.set_mode("GUIDED")
        if not c.armed():
            c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        for name, value in FLY_PARAMS.items():
            c.param_set(name, value, values[name].param_type if values[name] is not None else M.MAV_PARAM_TYPE_REAL32)

        # -- take-off to 5 m in GUIDED
        s0 = c.sim_s()
        f["takeoff.guided"] = c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, 5.0)
        c.m.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 200_000, 0, 0, 0, 0, 0)
        states = set()
        g = c.wait(lambda m: (m.get_type() == "EXTENDED_SYS_STATE" and states.add(m.landed_state) is None and False)
                   or (m.get_type() == "GLOBAL_POSITION_INT" and m.relative_alt >= 4750), 60.0 / speedup * 3)
        f["takeoff.sim_s"] = (g.time_boot_ms / 1000.0 - s0) if g is not None else None
        f["ess.takeoff.landed_states"] = tuple(sorted(states))
        c.pump(2.0 / speedup)  # settle
        ess = c.wait(lambda m: m.get_type() == "EXTENDED_SYS_STATE", 2.0)
        f["ess.air.landed_state"] = None if ess is None else ess.landed_state
        f["mode.after_takeoff"] = c.mode_now()
        f["takeoff.in_air"] = c.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, 8.0)

        # -- a 10 m goto north (SET_POSITION_TARGET_LOCAL_NED, position only)
        lp = c.wait(lambda m: m.get_type() == "GLOBAL_POSITION_INT", 2.0)
        start = (lp.lat, lp.lon)
        mask = 0b0000_1111_1111_1000  # position only
        lpn = c.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED", 2.0)
        north0 = lpn.x if lpn is not None else 0.0
        east0 = lpn.y if lpn is not None else 0.0
        s0 = c.sim_s()
        c.m.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, mask, north0 + 10.0, east0, lpn.z,
                                                   0, 0, 0, 0, 0, 0, 0, 0)

        def arrived(m: Any) -> bool:
            if m.get_type() != "GLOBAL_POSITION_INT":
                return False
            dn = (m.lat - start[0]) / 1e7 * 111_320.0
            return abs(dn - 10.0) < 0.5
        g = c.wait(arrived, 60.0 / speedup * 3)
        f["goto.sim_s"] = (g.time_boot_ms / 1000.0 - s0) if g is not None else None

        # -- the gripper in the air
        f["gripper.air.grab"] = c.command(M.MAV_CMD_DO_GRIPPER, 1, M.GRIPPER_ACTION_GRAB)
        f["gripper.air.release"] = c.command(M.MAV_CMD_DO_GRIPPER, 1, M.GRIPPER_ACTION_RELEASE)

        # -- modes in the air
        f["mode.air.BRAKE"] = c.set_mode("BRAKE")
        f["mode.air.GUIDED"] = c.set_mode("GUIDED")
        f["mode.air.RTL"] = c.set_mode("RTL")
        n = len(c.texts)
        f["mode.air.LAND"] = c.set_mode("LAND")
        ess = c.wait(lambda m: m.get_type() == "EXTENDED_SYS_STATE", 2.0)
        f["ess.land.landed_state"] = None if ess is None else ess.landed_state
        s0 = c.sim_s()
        touch = c.wait(lambda m: m.get_type() == "GLOBAL_POSITION_INT" and m.relative_alt < 200, 60.0)
        ground = c.wait(lambda m: m.get_type() == "EXTENDED_SYS_STATE" and m.landed_state == M.MAV_LANDED_STATE_ON_GROUND, 60.0)
        f["land.descent_sim_s"] = (touch.time_boot_ms / 1000.0 - s0) if touch is not None else None
        disarmed = c.wait(lambda m: m.get_type() == "HEARTBEAT" and not m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, 60.0)
        f["land.disarms"] = disarmed is not None
        f["land.touchdown_to_disarm_sim_s"] = (round(c.sim_s() - touch.time_boot_ms / 1000.0, 1)
                                               if (disarmed is not None and touch is not None) else None)
        f["land.texts"] = tuple(t for t in c.texts[n:] if "isarm" in t or "Land" in t)
        del ground
        f["mode.after_landing"] = c.mode_now()
    finally:
        c.close()
    return f


# ----------------------------------------------------------------------------- the table ---
@dataclass(frozen=True)
class Fact:
    """How the mock's value must compare with the firmware's: ``kind`` "equal", "ratio"
    (mock / SITL within [lo, hi]), "differs" (a deliberate difference, see the README: the
    mock's own value must be ``expect``), "sitl" (the SITL value comes from the SITL's
    param files, not the firmware: the mock must equal ``expect``)."""

    kind: str = "equal"
    lo: float = 0.0
    hi: float = 0.0
    expect: Any = None
    why: str = ""

    def check(self, mock: Any, sitl: Any) -> str | None:
        """None if the pair is within tolerance, else why not."""
        if self.kind == "equal":
            return None if mock == sitl else f"mock {mock!r} != SITL {sitl!r}"
        if self.kind == "ratio":
            if mock is None or sitl is None or not sitl:
                return f"mock {mock!r}, SITL {sitl!r}: no ratio"
            r = mock / sitl
            return None if self.lo <= r <= self.hi else f"mock/SITL = {r:.2f} outside [{self.lo}, {self.hi}]"
        if self.kind == "subset":
            return None if mock is not None and sitl is not None and set(mock) <= set(sitl) else f"mock {mock!r} not within SITL {sitl!r}"
        if self.kind in ("differs", "sitl"):
            return None if mock == self.expect else f"mock {mock!r}, expected {self.expect!r} ({self.why}); SITL {sitl!r}"
        raise ValueError(self.kind)


EQUAL = Fact()
_CONFIGURED = "the mock's vehicle is configured for a construction site (VehicleConfig), README 'Parameters'"
_NOT_MODELLED = "not implemented by the mock"
FACTS: dict[str, Fact] = {
    # flight: the mock is a point mass (no acceleration or jerk limits), so short legs are faster
    "takeoff.sim_s": Fact("ratio", 0.25, 0.7, why="5 m climb: SITL accelerates, the mock climbs at WPNAV_SPEED_UP at once"),
    "goto.sim_s": Fact("ratio", 0.3, 0.8, why="10 m leg at WPNAV_SPEED 500: SITL accelerates at WPNAV_ACCEL"),
    "land.descent_sim_s": Fact("ratio", 0.8, 1.2, why="5 m at LAND_SPEED 50 cm/s"),
    "land.touchdown_to_disarm_sim_s": Fact("ratio", 0.5, 1.5, why="SITL: its land detector; the mock: DISARM_DELAY"),
    "interval.GLOBAL_POSITION_INT.sim_hz": Fact("ratio", 0.8, 1.2),
    # ArduCopter's auto_disarm_check disarms an armed vehicle on the ground after DISARM_DELAY
    # (10 s); the mock does not (its DISARM_DELAY only times the disarm after a landing)
    "arm.idle_disarm_sim_s": Fact("differs", expect=None, why="no auto-disarm on the ground, README"),
    # SITL sends ON_GROUND for a moment after NAV_TAKEOFF, before TAKEOFF
    "ess.takeoff.landed_states": Fact("subset"),
    # capabilities of features the mock does not have
    "caps.TERRAIN": Fact("differs", expect=False, why=_NOT_MODELLED),
    "caps.FLIGHT_TERMINATION": Fact("differs", expect=False, why=_NOT_MODELLED),
    "caps.COMPASS_CALIBRATION": Fact("differs", expect=False, why=_NOT_MODELLED),
    "caps.FTP": Fact("differs", expect=False, why=_NOT_MODELLED),
    # parameters: the mock's configured values (real defaults in the README's table)
    "param.WPNAV_SPEED": Fact("differs", expect=200.0, why=_CONFIGURED),
    "param.WPNAV_SPEED_UP": Fact("differs", expect=100.0, why=_CONFIGURED),
    "param.WPNAV_SPEED_DN": Fact("differs", expect=100.0, why=_CONFIGURED),
    "param.WPNAV_RADIUS": Fact("differs", expect=30.0, why=_CONFIGURED),
    "param.RTL_ALT": Fact("differs", expect=500.0, why=_CONFIGURED),
    "param.PILOT_TKOFF_ALT": Fact("differs", expect=250.0, why=_CONFIGURED),
    "param.DISARM_DELAY": Fact("differs", expect=2.0, why=_CONFIGURED),
    "param.LAND_SPEED": Fact("differs", expect=100.0, why=_CONFIGURED + ": LAND_SPEED = the descent rate"),
    # ArduCopter 4.7-dev renamed SYSID_THISMAV to MAV_SYSID; the mock is 4.5/4.6, as released
    "param.SYSID_THISMAV": Fact("differs", expect=1.0, why="the 4.5/4.6 name"),
    "param.SYSID_THISMAV.type": Fact("differs", expect=4, why="the 4.5/4.6 name"),
    "param.MAV_SYSID": Fact("differs", expect=None, why="4.7's name"),
    "param.MAV_SYSID.type": Fact("differs", expect=None, why="4.7's name"),
    # set by the SITL's params/copter.parm, not the firmware's default (AC_Fence: 300 m)
    "param.FENCE_RADIUS": Fact("sitl", expect=300.0, why="copter.parm sets 150"),
}


def fact_rule(name: str) -> Fact:
    return FACTS.get(name, EQUAL)


RECORDED_SITL: dict[str, Any] = {
    'arm.early.armed': False,
    'arm.early.result': 'FAILED',
    'arm.early.text': 'Arm:',
    'arm.idle_disarm_sim_s': 11,
    'arm.in_rtl': 'FAILED',
    'arm.in_rtl.text': 'Arm:',
    'arm.ready.result': 'ACCEPTED',
    'caps.COMMAND_INT': True,
    'caps.COMPASS_CALIBRATION': True,
    'caps.COMPONENT_IMPLEMENTS_GIMBAL_MANAGER': False,
    'caps.FLIGHT_TERMINATION': True,
    'caps.FTP': True,
    'caps.MAVLINK2': True,
    'caps.MISSION_FENCE': True,
    'caps.MISSION_FLOAT': True,
    'caps.MISSION_INT': True,
    'caps.MISSION_RALLY': True,
    'caps.PARAM_ENCODE_BYTEWISE': False,
    'caps.PARAM_ENCODE_C_CAST': False,
    'caps.PARAM_FLOAT': True,
    'caps.SET_ATTITUDE_TARGET': True,
    'caps.SET_POSITION_TARGET_GLOBAL_INT': True,
    'caps.SET_POSITION_TARGET_LOCAL_NED': True,
    'caps.TERRAIN': True,
    'command.unknown': 'UNSUPPORTED',
    'ess.air.landed_state': 2,
    'ess.ground.landed_state': 1,
    'ess.land.landed_state': 4,
    'ess.takeoff.landed_states': (1, 3),
    'ess.vtol_state': 3,
    'fence.count': 0,
    'goto.sim_s': 4.1,
    'gripper.air.grab': 'ACCEPTED',
    'gripper.air.release': 'ACCEPTED',
    'gripper.ground.grab': 'ACCEPTED',
    'gripper.ground.grab.servo8': 1900,
    'gripper.ground.release': 'ACCEPTED',
    'gripper.ground.release.servo8': 1100,
    'gripper.ground.texts': ('Gripper load grabbing', 'Gripper load grabbed', 'Gripper load releasing', 'Gripper load released'),
    'hb.autopilot': 3,
    'hb.mode.boot': 'STABILIZE',
    'hb.type': 2,
    'interval.EXTENDED_SYS_STATE': 'ACCEPTED',
    'interval.GLOBAL_POSITION_INT': 'ACCEPTED',
    'interval.GLOBAL_POSITION_INT.sim_hz': 10.0,
    'interval.LOCAL_POSITION_NED': 'ACCEPTED',
    'interval.unknown_message': 'DENIED',
    'interval.unknown_message.texts': ('No ap_message for mavlink id (12999)',),
    'land.descent_sim_s': 9.9,
    'land.disarms': True,
    'land.texts': ('Disarming motors',),
    'land.touchdown_to_disarm_sim_s': 2.9,
    'mission.clear.ack': 0,
    'mission.clear.texts': (),
    'mission.count': 1,
    'mission.count.after_clear': 0,
    'mission.item0.command': 16,
    'mission.item0.frame': 0,
    'mission.item0.is_home': True,
    'mission.upload_empty.ack': 0,
    'mission.upload_empty.texts': ('Flight plan received',),
    'mode.after_landing': 'LAND',
    'mode.after_rtl.disarmed': 'RTL',
    'mode.after_takeoff': 'GUIDED',
    'mode.air.BRAKE': ('ACCEPTED', 'BRAKE'),
    'mode.air.GUIDED': ('ACCEPTED', 'GUIDED'),
    'mode.air.LAND': ('ACCEPTED', 'LAND'),
    'mode.air.RTL': ('ACCEPTED', 'RTL'),
    'mode.armed_ground.BRAKE': ('ACCEPTED', 'BRAKE'),
    'mode.disarmed.BRAKE': ('ACCEPTED', 'BRAKE'),
    'mode.disarmed.GUIDED': ('ACCEPTED', 'GUIDED'),
    'mode.disarmed.LAND': ('ACCEPTED', 'LAND'),
    'mode.disarmed.RTL': ('ACCEPTED', 'RTL'),
    'mode.early.GUIDED': 'ACCEPTED',
    'mode.early.GUIDED.text': 'none',
    'param.ARMING_CHECK': 1.0,
    'param.ARMING_CHECK.type': 6,
    'param.BATT_CAPACITY': 3300.0,
    'param.BATT_CAPACITY.type': 6,
    'param.BATT_FS_CRT_ACT': 0.0,
    'param.BATT_FS_CRT_ACT.type': 2,
    'param.BATT_FS_LOW_ACT': 0.0,
    'param.BATT_FS_LOW_ACT.type': 2,
    'param.BATT_LOW_VOLT': 10.5,
    'param.BATT_LOW_VOLT.type': 9,
    'param.DISARM_DELAY': 10.0,
    'param.DISARM_DELAY.type': 2,
    'param.FENCE_ACTION': 1.0,
    'param.FENCE_ACTION.type': 2,
    'param.FENCE_ALT_MAX': 100.0,
    'param.FENCE_ALT_MAX.type': 9,
    'param.FENCE_ENABLE': 0.0,
    'param.FENCE_ENABLE.type': 2,
    'param.FENCE_RADIUS': 150.0,
    'param.FENCE_RADIUS.type': 9,
    'param.FENCE_TYPE': 7.0,
    'param.FENCE_TYPE.type': 2,
    'param.FRAME_CLASS': 1.0,
    'param.FRAME_CLASS.type': 2,
    'param.FS_EKF_ACTION': 1.0,
    'param.FS_EKF_ACTION.type': 2,
    'param.FS_EKF_THRESH': 0.8,
    'param.FS_EKF_THRESH.type': 9,
    'param.FS_GCS_ENABLE': 0.0,
    'param.FS_GCS_ENABLE.type': 2,
    'param.FS_GCS_TIMEOUT': 5.0,
    'param.FS_GCS_TIMEOUT.type': 9,
    'param.FS_OPTIONS': 16.0,
    'param.FS_OPTIONS.type': 6,
    'param.FS_THR_ENABLE': 1.0,
    'param.FS_THR_ENABLE.type': 2,
    'param.GRIP_ENABLE': 1.0,
    'param.GRIP_ENABLE.type': 2,
    'param.GRIP_GRAB': 1900.0,
    'param.GRIP_GRAB.type': 4,
    'param.GRIP_NEUTRAL': 1500.0,
    'param.GRIP_NEUTRAL.type': 4,
    'param.GRIP_REGRAB': 0.0,
    'param.GRIP_REGRAB.type': 2,
    'param.GRIP_RELEASE': 1100.0,
    'param.GRIP_RELEASE.type': 4,
    'param.GRIP_TYPE': 1.0,
    'param.GRIP_TYPE.type': 2,
    'param.GUID_TIMEOUT': 3.0,
    'param.GUID_TIMEOUT.type': 9,
    'param.LAND_SPEED': 50.0,
    'param.LAND_SPEED.type': 4,
    'param.MAV_SYSID': 1.0,
    'param.MAV_SYSID.type': 4,
    'param.PILOT_TKOFF_ALT': 0.0,
    'param.PILOT_TKOFF_ALT.type': 9,
    'param.RALLY_INCL_HOME': 1.0,
    'param.RALLY_INCL_HOME.type': 2,
    'param.RALLY_LIMIT_KM': 0.3,
    'param.RALLY_LIMIT_KM.type': 9,
    'param.RC_FS_TIMEOUT': 1.0,
    'param.RC_FS_TIMEOUT.type': 9,
    'param.RTL_ALT': 1500.0,
    'param.RTL_ALT.type': 6,
    'param.SIM_SPEEDUP': 5.0,
    'param.SIM_SPEEDUP.type': 9,
    'param.SYSID_THISMAV': None,
    'param.SYSID_THISMAV.type': None,
    'param.WPNAV_ACCEL': 250.0,
    'param.WPNAV_ACCEL.type': 9,
    'param.WPNAV_RADIUS': 200.0,
    'param.WPNAV_RADIUS.type': 9,
    'param.WPNAV_SPEED': 1000.0,
    'param.WPNAV_SPEED.type': 9,
    'param.WPNAV_SPEED_DN': 150.0,
    'param.WPNAV_SPEED_DN.type': 9,
    'param.WPNAV_SPEED_UP': 250.0,
    'param.WPNAV_SPEED_UP.type': 9,
    'rally.count': 0,
    'request.AUTOPILOT_VERSION': 'ACCEPTED',
    'request.EXTENDED_SYS_STATE': 'ACCEPTED',
    'request.unknown_message': 'FAILED',
    'request.unknown_message.texts': (),
    'rtl.disarmed': 'ACCEPTED',
    'takeoff.disarmed': 'FAILED',
    'takeoff.guided': 'ACCEPTED',
    'takeoff.in_air': 'FAILED',
    'takeoff.not_guided': 'FAILED',
    'takeoff.sim_s': 5.2,
    'version.major': 4,
}
"""What ArduCopter SITL V4.7.0-dev (``../shared/ardupilot``, speed-up 5) answered to :func:`probe`,
recorded on 2026-12-18: the mock is checked against it without SITL (``test_mock_matches_recorded_sitl``);
with SITL, ``test_recorded_sitl_is_current`` says when the firmware's answers have moved."""

TIMED = ("takeoff.sim_s", "goto.sim_s", "land.descent_sim_s", "interval.GLOBAL_POSITION_INT.sim_hz", "arm.idle_disarm_sim_s",
         "land.touchdown_to_disarm_sim_s")
"""Measured durations and rates: compared with a ratio band, not recorded exactly."""


# ----------------------------------------------------------------------------- the runs ---
def run_sitl_probe(facts: dict[str, Any] | None = None) -> dict[str, Any]:
    """One fresh ArduCopter SITL instance (:class:`~skymason.mission.sitl.SitlFleet`: its own
    temp dir, free ports, copter.parm + gripper.parm), probed from its first heartbeat."""
    from skymason.mission.sitl import SitlFleet

    async def main() -> dict[str, Any]:
        async with SitlFleet([HOME], speedup=SPEEDUP, binary=SITL_BIN) as fleet:
            return await asyncio.to_thread(probe, fleet.urls[0], speedup=SPEEDUP, facts=facts)

    return asyncio.run(main())


MOCK_OPTIONS: dict[str, Any] = {"builtin_site": False, "armable_after_s": 10.0}
"""The mock as a plain autopilot (``builtin_site=False``: no site, DO_GRIPPER ACCEPTED once the
servo moved, as AP_Gripper's), not armable for its first 10 s (ArduCopter's EKF settling takes
40-50 s; the facts do not depend on how long)."""


def run_mock_probe(facts: dict[str, Any] | None = None) -> dict[str, Any]:
    from skymason.mock_autopilot.fleet import MockFleet

    async def main() -> dict[str, Any]:
        async with MockFleet(n=1, autopilot="ardupilot", speedup=SPEEDUP, home=HOME, **MOCK_OPTIONS) as fleet:
            return await asyncio.to_thread(probe, fleet.connection_strings[0], speedup=SPEEDUP, facts=facts)

    return asyncio.run(main())


_cache: dict[str, dict[str, Any]] = {}


def _probe(which: str) -> dict[str, Any]:
    if which not in _cache:
        _cache[which] = run_mock_probe() if which == "mock" else run_sitl_probe()
    return _cache[which]


@pytest.fixture(scope="module")
def sitl() -> dict[str, Any]:
    """The SITL instance's facts (probed once for the module), or one skip line without SITL."""
    from skymason.mission.sitl import sitl_unavailable

    why = sitl_unavailable(SITL_BIN)
    if why is not None:
        pytest.skip(why)
    return _probe("sitl")


def format_table(mock: dict[str, Any], sitl: dict[str, Any]) -> str:
    rows = [f"{'fact':38} {'mock':30} {'SITL':30} verdict"]
    for name in sorted(set(mock) | set(sitl)):
        rule = fact_rule(name)
        bad = rule.check(mock.get(name), sitl.get(name))
        verdict = "ok" if bad is None else "DIFFERS"
        if bad is None and rule.kind != "equal":
            verdict = f"ok ({rule.kind})"
        rows.append(f"{name:38} {mock.get(name)!r:30} {sitl.get(name)!r:30} {verdict}")
    return "\n".join(rows)


def _differences(mock: dict[str, Any], sitl: dict[str, Any]) -> dict[str, str]:
    out = {}
    for name in sorted(set(mock) | set(sitl)):
        bad = fact_rule(name).check(mock.get(name), sitl.get(name))
        if bad is not None:
            out[name] = bad
    return out


# -- without SITL: the mock against the recorded firmware answers
@pytest.mark.timeout(120)
def test_mock_matches_recorded_sitl():
    """Every fact of the mock within its tolerance of what ArduCopter SITL answered (recorded);
    the failure lists each fact that differs."""
    mock = _probe("mock")
    assert set(mock) == set(RECORDED_SITL), "the probe's facts changed: record SITL again"
    assert _differences(mock, RECORDED_SITL) == {}


# -- with SITL: one instance, probed once for the module
def _fact_table(mock: dict[str, Any], sitl: dict[str, Any], capsys: Any) -> None:
    with capsys.disabled():
        print("\n" + format_table(mock, sitl))
    assert _differences(mock, sitl) == {}


def _recorded_is_current(sitl: dict[str, Any]) -> None:
    """The recorded firmware answers are the live SITL's (durations within 25 %)."""
    moved = {}
    for name, value in RECORDED_SITL.items():
        live = sitl.get(name)
        if name in TIMED:
            ok = live is not None and abs(live - value) <= 0.25 * abs(value)
        else:
            ok = live == value
        if not ok:
            moved[name] = (value, live)
    assert moved == {}, f"SITL answers differ from RECORDED_SITL (recorded, live): {moved}"


@pytest.mark.sitl
@pytest.mark.timeout(240)
@pytest.mark.parametrize("check", ["table", "recorded", *(f"fact:{name}" for name in sorted(RECORDED_SITL))])
def test_against_sitl(sitl, check, capsys):
    """``table``: every fact within its tolerance (the table printed); ``recorded``: the live SITL
    still answers as :data:`RECORDED_SITL`; ``fact:NAME``: that one fact, mock against live SITL."""
    mock = _probe("mock")
    if check == "table":
        _fact_table(mock, sitl, capsys)
    elif check == "recorded":
        _recorded_is_current(sitl)
    else:
        name = check.removeprefix("fact:")
        bad = fact_rule(name).check(mock.get(name), sitl.get(name))
        assert bad is None, f"{name}: {bad}"


if __name__ == "__main__":  # python tests/test_mock_vs_sitl.py mock|sitl: one side's facts, as JSON
    import json
    import sys
    t = time.monotonic()
    facts: dict[str, Any] = {}
    try:
        run_mock_probe(facts) if sys.argv[1] == "mock" else run_sitl_probe(facts)
    finally:
        facts["_wall_s"] = round(time.monotonic() - t, 1)
        print(json.dumps(facts, default=repr, indent=0))

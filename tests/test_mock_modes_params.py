"""Issue 13 on the mock autopilot: the flight modes reported through a mission, RTL and land as
PX4 and ArduCopter report them, and the common parameters with their real names, defaults
and effects (sans-IO)."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as M

from skymason.mock_autopilot.params import MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32
from tests.mock_scenarios import acked, airborne, fly_mission, landed, make, set_param


def modes_seen(h, until, timeout_s=120.0):
    """The HEARTBEAT modes (names) in order, each once per change, until ``until()``."""
    seen: list[str] = []

    def note():
        for m in h.run(0.2):
            if m.get_type() == "HEARTBEAT":
                name = h.vehicle.modes.from_custom_mode(m.custom_mode).name
                if not seen or seen[-1] != name:
                    seen.append(name)
        return until()

    assert h.run_until(note, timeout_s=timeout_s, step_s=0.01)
    return seen


# --------------------------------------------------------------------------- modes ---
def test_px4_mission_rtl_item_switches_to_return_which_lands():
    h = make("px4")
    airborne(h)
    fly_mission(h, [(10.0, 0.0, 5.0)], rtl=True)
    seen = modes_seen(h, lambda: landed(h))
    assert seen[:2] == ["MISSION", "RTL"]  # AUTO.MISSION, then AUTO.RTL, also while it lands
    reached = [m.seq for m in h.received if m.get_type() == "MISSION_ITEM_REACHED"]
    assert reached == [0, 1]  # the waypoint and the RTL item
    cur = [m for m in h.received if m.get_type() == "MISSION_CURRENT"][-1]
    assert cur.mission_state == M.MISSION_STATE_COMPLETE
    landing = [m for m in h.received if m.get_type() == "EXTENDED_SYS_STATE" and m.landed_state == M.MAV_LANDED_STATE_LANDING]
    assert landing  # it landed in RTL mode
    assert math.hypot(h.vehicle.position.north_m, h.vehicle.position.east_m) < 0.05


def test_px4_mission_land_item_lands_in_mission_mode():
    h = make("px4")
    airborne(h)
    fly_mission(h, [(10.0, 0.0, 5.0)], land=True)
    seen = modes_seen(h, lambda: h.vehicle.kin.on_ground)
    assert seen == ["MISSION"]  # PX4 flies a mission's landing in Mission mode


def test_ardupilot_mission_rtl_stays_in_auto():
    h = make("ardupilot")
    airborne(h)
    fly_mission(h, [(10.0, 0.0, 5.0)], rtl=True)
    seen = modes_seen(h, lambda: landed(h))
    assert seen == ["AUTO"]  # ModeAuto flies its RTL item itself
    assert math.hypot(h.vehicle.position.north_m, h.vehicle.position.east_m) < 0.05


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_rtl_and_land_commands_report_their_modes_until_landed(autopilot):
    h = make(autopilot)
    airborne(h)
    assert acked(h.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)) == M.MAV_RESULT_ACCEPTED
    assert modes_seen(h, lambda: h.vehicle.kin.on_ground)[0] == "RTL"
    h = make(autopilot)
    airborne(h)
    assert acked(h.command(M.MAV_CMD_NAV_LAND)) == M.MAV_RESULT_ACCEPTED
    assert modes_seen(h, lambda: h.vehicle.kin.on_ground) == ["LAND"]


# ---------------------------------------------------------------------- parameters ---
R, I = MAV_PARAM_TYPE_REAL32, MAV_PARAM_TYPE_INT32
I8, I16 = M.MAV_PARAM_TYPE_INT8, M.MAV_PARAM_TYPE_INT16
PX4_DEFAULTS = {  # the real defaults (PX4 v1.14+ parameter files)
    "GF_ACTION": (I, 2), "GF_MAX_HOR_DIST": (R, 0.0), "GF_MAX_VER_DIST": (R, 0.0),
    "NAV_DLL_ACT": (I, 0), "COM_DL_LOSS_T": (I, 10), "COM_DLL_EXCEPT": (I, 0),
    "NAV_RCL_ACT": (I, 2), "COM_RC_LOSS_T": (R, 0.5), "COM_RCL_EXCEPT": (I, 0),
    "COM_LOW_BAT_ACT": (I, 0), "BAT_LOW_THR": (R, 0.15), "BAT_CRIT_THR": (R, 0.07), "BAT_EMERGEN_THR": (R, 0.05),
    "EKF2_NOAID_TOUT": (I, 5_000_000), "COM_POS_FS_EPH": (R, 5.0),
    "MIS_TAKEOFF_ALT": (R, 2.5), "COM_DISARM_LAND": (R, 2.0),
}
ARDUPILOT_DEFAULTS = {  # the real defaults (ArduCopter 4.5+)
    "FENCE_ENABLE": (I8, 0), "FENCE_TYPE": (I8, 7), "FENCE_ACTION": (I8, 1), "FENCE_ALT_MAX": (R, 100.0),
    "FENCE_RADIUS": (R, 300.0), "FENCE_OPTIONS": (I16, 0),
    "FS_GCS_ENABLE": (I8, 0), "FS_GCS_TIMEOUT": (R, 5.0), "FS_THR_ENABLE": (I8, 1), "RC_FS_TIMEOUT": (R, 1.0),
    "BATT_FS_LOW_ACT": (I8, 0), "BATT_FS_CRT_ACT": (I8, 0), "BATT_LOW_VOLT": (R, 10.5), "BATT_CRT_VOLT": (R, 0.0),
    "BATT_LOW_MAH": (R, 0.0), "BATT_CRT_MAH": (R, 0.0), "BATT_LOW_TIMER": (I8, 10), "BATT_CAPACITY": (I, 3300),
    "FS_EKF_ACTION": (I8, 1), "RALLY_LIMIT_KM": (R, 0.3), "RALLY_INCL_HOME": (I8, 1),
}
MOCK_DEFAULTS = {  # where the mock's vehicle is set up differently from the autopilot's factory default (README)
    "px4": {"PD_GRIPPER_EN": 1, "SYS_FAILURE_EN": 1, "MPC_XY_CRUISE": 2.0, "MPC_Z_VEL_MAX_UP": 1.0,
            "MPC_Z_VEL_MAX_DN": 1.0, "NAV_ACC_RAD": 0.3, "RTL_RETURN_ALT": 5.0},
    "ardupilot": {"GRIP_ENABLE": 1, "PILOT_TKOFF_ALT": 250.0, "WPNAV_SPEED": 200.0, "WPNAV_SPEED_UP": 100.0,
                  "WPNAV_SPEED_DN": 100.0, "WPNAV_RADIUS": 30.0, "RTL_ALT": 500, "DISARM_DELAY": 2},
}


@pytest.mark.parametrize("autopilot, table", [("px4", PX4_DEFAULTS), ("ardupilot", ARDUPILOT_DEFAULTS)])
def test_parameters_have_their_real_names_types_and_defaults(autopilot, table):
    h = make(autopilot)
    replies = h.send(h.gcs.param_request_list_encode(1, 1))
    values = {str(m.param_id): m for m in replies if m.get_type() == "PARAM_VALUE"}
    for name, (ptype, default) in table.items():
        assert name in values, name
        assert values[name].param_type == ptype, name
        assert h.vehicle.params.get(name) == pytest.approx(default), name
    for name, value in MOCK_DEFAULTS[autopilot].items():
        assert h.vehicle.params.get(name) == pytest.approx(value), name
    assert all(len(n) <= 16 for n in values)


def _time_to(h, predicate, timeout_s=60.0):
    t0 = h.now
    assert h.run_until(predicate, timeout_s=timeout_s, step_s=0.05)
    return h.now - t0


@pytest.mark.parametrize("autopilot, name, value", [("px4", "MPC_XY_CRUISE", 4.0), ("ardupilot", "WPNAV_SPEED", 400.0)])
def test_cruise_speed_parameter_takes_effect(autopilot, name, value):
    h = make(autopilot)
    airborne(h)
    set_param(h, name, value)
    fly_mission(h, [(20.0, 0.0, 5.0)])
    assert _time_to(h, lambda: h.vehicle.position.north_m > 19.99) == pytest.approx(5.0, abs=0.2)  # 20 m at 4 m/s


@pytest.mark.parametrize("autopilot, name, value", [("px4", "MPC_Z_VEL_MAX_UP", 2.0), ("ardupilot", "WPNAV_SPEED_UP", 200.0)])
def test_climb_speed_parameter_takes_effect(autopilot, name, value):
    h = make(autopilot)
    set_param(h, name, value)
    airborne(h, alt=2.0)
    fly_mission(h, [(0.0, 0.0, 12.0)])
    assert _time_to(h, lambda: -h.vehicle.position.down_m > 11.99) == pytest.approx(5.0, abs=0.2)  # 10 m at 2 m/s


@pytest.mark.parametrize("autopilot, name, value", [("px4", "MIS_TAKEOFF_ALT", 4.0), ("ardupilot", "PILOT_TKOFF_ALT", 400.0)])
def test_takeoff_altitude_parameter_takes_effect(autopilot, name, value):
    h = make(autopilot)
    set_param(h, name, value)
    assert acked(h.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == 0
    if autopilot == "ardupilot":
        assert acked(h.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)) == 0
        assert acked(h.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0)) == 0  # no altitude: PILOT_TKOFF_ALT
    else:
        assert acked(h.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)) == 0
    h.run(10.0)
    assert -h.vehicle.position.down_m == pytest.approx(4.0, abs=0.01)


@pytest.mark.parametrize("autopilot, name, value", [("px4", "RTL_RETURN_ALT", 9.0), ("ardupilot", "RTL_ALT", 900)])
def test_rtl_altitude_parameter_takes_effect(autopilot, name, value):
    h = make(autopilot)
    set_param(h, name, value)
    airborne(h, alt=3.0)
    assert acked(h.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)) == 0
    top = 0.0

    def done():
        nonlocal top
        top = max(top, -h.vehicle.position.down_m)
        return landed(h)

    h.run_until(done, timeout_s=60, step_s=0.1)
    assert top == pytest.approx(9.0, abs=0.01)


@pytest.mark.parametrize("autopilot, name, refused", [("px4", "PD_GRIPPER_EN", M.MAV_RESULT_UNSUPPORTED),
                                                      ("ardupilot", "GRIP_ENABLE", M.MAV_RESULT_FAILED)])
def test_gripper_enable_parameter_takes_effect(autopilot, name, refused):
    h = make(autopilot)
    assert acked(h.command(M.MAV_CMD_DO_GRIPPER, 1, 1)) != refused  # enabled: the gripper's contract answers
    set_param(h, name, 0)
    assert acked(h.command(M.MAV_CMD_DO_GRIPPER, 1, 1)) == refused
    assert any("Gripper disabled" in m.text for m in h.received if m.get_type() == "STATUSTEXT")

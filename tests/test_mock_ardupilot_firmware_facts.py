"""The mock's ArduPilot flavour where ArduCopter SITL (V4.7.0-dev) showed it wrong (issue 21
item 3, ``tests/test_mock_vs_sitl.py``): each fix on its own, sans-IO, no SITL needed. The PX4
flavour keeps its own answers."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as M

from skymason.mock_autopilot.testing import VehicleHarness
from skymason.mock_autopilot.vehicle import MockVehicle, VehicleConfig


def make(autopilot: str = "ardupilot", **kw) -> VehicleHarness:
    h = VehicleHarness(MockVehicle(VehicleConfig(1, autopilot=autopilot, **kw)))
    h.run(1.0)
    return h


def result(h: VehicleHarness, command: int, *params: float) -> int:
    ack = h.command(command, *params)
    assert ack is not None, "no COMMAND_ACK"
    return ack.result


def texts(h: VehicleHarness) -> list[str]:
    return [m.text for m in h.received if m.get_type() == "STATUSTEXT"]


def set_mode(h: VehicleHarness, number: int) -> int:
    return result(h, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)


def test_arming_before_the_checks_pass_fails_with_an_arm_statustext():
    h = make(armable_after_s=10.0)
    assert result(h, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_FAILED
    assert "Arm: Need Position Estimate" in texts(h)
    px4 = make("px4", armable_after_s=10.0)
    assert result(px4, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_TEMPORARILY_REJECTED


@pytest.mark.parametrize("mode, name", [(6, "RTL"), (9, "LAND")])
def test_arming_in_a_mode_that_is_not_armable_fails(mode, name):
    h = make()
    assert set_mode(h, mode) == M.MAV_RESULT_ACCEPTED
    assert result(h, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_FAILED
    assert f"Arm: {name} mode not armable" in texts(h)


def test_arming_and_disarming_say_so_as_arducopter():
    h = make()
    assert result(h, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert result(h, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == M.MAV_RESULT_ACCEPTED
    assert "Arming motors" in texts(h) and "Disarming motors" in texts(h)


def test_takeoff_disarmed_fails_and_rtl_disarmed_switches_mode():
    h = make()
    assert set_mode(h, 4) == M.MAV_RESULT_ACCEPTED  # GUIDED
    assert result(h, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0) == M.MAV_RESULT_FAILED
    assert result(h, M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_ACCEPTED
    assert h.vehicle.mode.name == "RTL" and not h.vehicle.armed
    px4 = make("px4")
    assert result(px4, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 500.0) == M.MAV_RESULT_DENIED
    assert result(px4, M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_DENIED


def test_takeoff_in_the_air_fails():
    h = make()
    assert set_mode(h, 4) == M.MAV_RESULT_ACCEPTED
    assert result(h, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert result(h, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0) == M.MAV_RESULT_ACCEPTED
    h.run(1.0)
    assert result(h, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 8.0) == M.MAV_RESULT_FAILED  # "can't takeoff again"
    h.run(5.0)
    assert h.vehicle.position.down_m == pytest.approx(-3.0)


def test_requests_for_unknown_messages():
    h = make()
    assert result(h, M.MAV_CMD_REQUEST_MESSAGE, 12999) == M.MAV_RESULT_FAILED
    assert result(h, M.MAV_CMD_SET_MESSAGE_INTERVAL, 12999, 100_000) == M.MAV_RESULT_DENIED
    px4 = make("px4")
    assert result(px4, M.MAV_CMD_REQUEST_MESSAGE, 12999) == M.MAV_RESULT_UNSUPPORTED
    assert result(px4, M.MAV_CMD_SET_MESSAGE_INTERVAL, 12999, 100_000) == M.MAV_RESULT_UNSUPPORTED


def test_statustexts_of_an_unknown_interval_a_mission_upload_and_the_gripper():
    h = make(builtin_site=False)
    assert result(h, M.MAV_CMD_SET_MESSAGE_INTERVAL, 12999, 100_000) == M.MAV_RESULT_DENIED
    assert texts(h)[-1] == "No ap_message for mavlink id (12999)"
    out = h.send(h.gcs.mission_count_encode(1, 1, 0, 0))
    assert [m.text for m in out if m.get_type() == "STATUSTEXT"] == ["Flight plan received"]
    n = len(texts(h))
    assert result(h, M.MAV_CMD_DO_GRIPPER, 1, M.GRIPPER_ACTION_GRAB) == M.MAV_RESULT_ACCEPTED
    h.run(1.0)
    assert result(h, M.MAV_CMD_DO_GRIPPER, 1, M.GRIPPER_ACTION_RELEASE) == M.MAV_RESULT_ACCEPTED
    assert result(h, M.MAV_CMD_DO_GRIPPER, 1, M.GRIPPER_ACTION_GRAB) == M.MAV_RESULT_ACCEPTED  # before the release is over
    h.run(1.0)
    assert texts(h)[n:] == ["Gripper load grabbing", "Gripper load grabbed", "Gripper load releasing",
                            "Gripper load grabbing", "Gripper load grabbed"]
    px4 = make("px4")
    out = px4.send(px4.gcs.mission_count_encode(1, 1, 0, 0))
    assert [m for m in out if m.get_type() == "STATUSTEXT"] == []


def test_autopilot_version_capabilities():
    h = make()
    assert result(h, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == M.MAV_RESULT_ACCEPTED
    caps = [m for m in h.received if m.get_type() == "AUTOPILOT_VERSION"][-1].capabilities
    assert caps & M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    assert not caps & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST  # ArduCopter sets neither encoding bit
    assert not caps & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE


def _download(h: VehicleHarness) -> list:
    out = h.send(h.gcs.mission_request_list_encode(1, 1, 0))
    count = [m for m in out if m.get_type() == "MISSION_COUNT"][-1].count
    items = []
    for seq in range(count):
        got = h.send(h.gcs.mission_request_int_encode(1, 1, seq, 0))
        items += [m for m in got if m.get_type() == "MISSION_ITEM_INT"]
    return items


def test_an_empty_mission_lists_home_as_item_0_until_cleared():
    h = make(spawn=(3.0, 4.0, 0.0))
    items = _download(h)
    assert len(items) == 1
    home = [m for m in h.send(h.gcs.command_long_encode(1, 1, M.MAV_CMD_GET_HOME_POSITION, 0, 0, 0, 0, 0, 0, 0, 0))
            if m.get_type() == "HOME_POSITION"][-1]
    it = items[0]
    assert (it.seq, it.command, it.frame) == (0, M.MAV_CMD_NAV_WAYPOINT, M.MAV_FRAME_GLOBAL)
    assert (it.x, it.y) == (home.latitude, home.longitude) and it.z == pytest.approx(home.altitude / 1000)
    assert h.vehicle.mission_state == M.MISSION_STATE_NO_MISSION  # (nothing to fly)
    acks = h.send(h.gcs.mission_clear_all_encode(1, 1, 0))
    assert [m.type for m in acks if m.get_type() == "MISSION_ACK"] == [M.MAV_MISSION_ACCEPTED]
    assert _download(h) == []
    assert _download(make("px4")) == []


def test_parameters_clients_read():
    h = make(speedup=5.0)
    p = h.vehicle.params
    for name, value in {"GRIP_TYPE": 1, "GRIP_GRAB": 1900, "GRIP_RELEASE": 1100, "GRIP_NEUTRAL": 1500, "GRIP_REGRAB": 0,
                        "WPNAV_ACCEL": 250, "FS_EKF_THRESH": 0.8, "FS_OPTIONS": 16, "GUID_TIMEOUT": 3.0,
                        "SIM_SPEEDUP": 5.0}.items():
        assert p.get(name) == pytest.approx(value), name
    types = {s.name: s.ptype for s in p.specs}
    assert types["RTL_ALT"] == types["ARMING_CHECK"] == types["FS_OPTIONS"] == 6  # INT32, as AP_Int32


def param_set(h: VehicleHarness, name: str, value: float) -> None:
    h.send(h.gcs.param_set_encode(1, 1, name.encode(), value, M.MAV_PARAM_TYPE_INT16))
    assert h.vehicle.params.get(name) == value


def _land_from(h: VehicleHarness, height_m: float) -> float:
    """Take off to ``height_m`` in GUIDED, LAND; sim seconds from LAND to touchdown."""
    assert set_mode(h, 4) == M.MAV_RESULT_ACCEPTED
    assert result(h, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert result(h, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, height_m) == M.MAV_RESULT_ACCEPTED
    assert h.run_until(lambda: h.vehicle.position.down_m <= -height_m + 0.01, timeout_s=60.0, step_s=0.1)
    assert set_mode(h, 9) == M.MAV_RESULT_ACCEPTED
    t0 = h.now
    assert h.run_until(lambda: h.vehicle.position.down_m >= -0.01, timeout_s=120.0, step_s=0.1)
    return h.now - t0


def test_land_comes_down_at_land_speed_below_10_m():
    h = make()
    param_set(h, "LAND_SPEED", 50.0)
    assert _land_from(h, 5.0) == pytest.approx(10.0, abs=0.2)  # 5 m at 0.5 m/s (SITL: 9.8-10 s)
    h = make()
    param_set(h, "LAND_SPEED", 50.0)
    assert _land_from(h, 14.0) == pytest.approx(4.0 + 20.0, abs=0.3)  # 4 m at WPNAV_SPEED_DN 1 m/s, then 10 m at 0.5
    assert _land_from(make(), 5.0) == pytest.approx(5.0, abs=0.2)  # the default LAND_SPEED: the descent rate

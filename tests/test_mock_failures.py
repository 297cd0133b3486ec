"""MAV_CMD_INJECT_FAILURE on the mock autopilot (issue 13): what each supported failure does to
telemetry and behaviour with each flavour's failsafe parameters, what is refused, and how a
skymason mission reacts to a GPS loss (over UDP, with the pymavlink adapter)."""

from __future__ import annotations

import asyncio
import math
import re
import statistics

import pytest
from pymavlink.dialects.v20 import common as M

from skymason.mission.config import MissionConfig
from skymason.mission.events import EventLog
from skymason.mission.mavlink_backend import fly
from skymason.mission.pick_and_place import MAX_VEHICLE_ERRORS
from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.library import load_structure
from tests.helpers import mission_fleet
from tests.mock_scenarios import acked, airborne, fly_mission, landed, latlon, make, mode, set_param, texts

GPS, BATTERY, RC, LINK, MOTOR = (M.FAILURE_UNIT_SENSOR_GPS, M.FAILURE_UNIT_SYSTEM_BATTERY, M.FAILURE_UNIT_SYSTEM_RC_SIGNAL,
                                 M.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL, M.FAILURE_UNIT_SYSTEM_MOTOR)
OFF, WRONG, OK = M.FAILURE_TYPE_OFF, M.FAILURE_TYPE_WRONG, M.FAILURE_TYPE_OK


def inject(h, unit, ftype):
    return acked(h.command(M.MAV_CMD_INJECT_FAILURE, unit, ftype, 0))


def last(h, msg_type, seconds=1.5):
    got = [m for m in h.run(seconds) if m.get_type() == msg_type]
    assert got, f"no {msg_type}"
    return got[-1]


# ------------------------------------------------------------------------ refused ---
UNSUPPORTED = [(u, t) for u in (M.FAILURE_UNIT_SENSOR_GYRO, M.FAILURE_UNIT_SENSOR_ACCEL, M.FAILURE_UNIT_SENSOR_MAG,
                                M.FAILURE_UNIT_SENSOR_BARO, M.FAILURE_UNIT_SENSOR_OPTICAL_FLOW, M.FAILURE_UNIT_SENSOR_VIO,
                                M.FAILURE_UNIT_SENSOR_DISTANCE_SENSOR, M.FAILURE_UNIT_SENSOR_AIRSPEED,
                                M.FAILURE_UNIT_SYSTEM_SERVO, M.FAILURE_UNIT_SYSTEM_AVOIDANCE, 99)
               for t in (OK, OFF, WRONG)]
UNSUPPORTED += [(GPS, t) for t in (M.FAILURE_TYPE_STUCK, M.FAILURE_TYPE_GARBAGE, M.FAILURE_TYPE_SLOW,
                                   M.FAILURE_TYPE_DELAYED, M.FAILURE_TYPE_INTERMITTENT)]
UNSUPPORTED += [(RC, WRONG), (LINK, M.FAILURE_TYPE_SLOW), (MOTOR, WRONG), (BATTERY, M.FAILURE_TYPE_STUCK)]


@pytest.mark.parametrize("unit, ftype", UNSUPPORTED)
def test_what_the_mock_does_not_simulate_is_refused(unit, ftype):
    h = make()
    assert inject(h, unit, ftype) == M.MAV_RESULT_UNSUPPORTED
    assert h.vehicle.failures == {} and any(t.startswith("Unsupported failure") for t in texts(h.received))


def test_authorisation_rules_are_kept():
    h = make(allow_fault_injection=False)
    assert inject(h, GPS, OFF) == M.MAV_RESULT_DENIED and h.vehicle.refused["INJECT_FAILURE"] == 1
    h = make()
    set_param(h, "SYS_FAILURE_EN", 0)
    assert inject(h, GPS, OFF) == M.MAV_RESULT_DENIED and h.vehicle.failures == {}


# ------------------------------------------------------------------------------ GPS ---
def test_px4_gps_loss_no_fix_then_descend_and_land():
    h = make("px4")
    airborne(h)
    assert inject(h, GPS, OFF) == M.MAV_RESULT_ACCEPTED
    gps = last(h, "GPS_RAW_INT")
    assert (gps.fix_type, gps.satellites_visible, gps.eph, gps.lat) == (M.GPS_FIX_TYPE_NO_GPS, 0, 65535, 0)
    sys = last(h, "SYS_STATUS")
    assert not sys.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_GPS
    assert mode(h) == "HOLD"  # dead reckoning: EKF2_NOAID_TOUT (5 s) not over yet
    assert h.run_until(lambda: mode(h) == "LAND", timeout_s=5.0, step_s=0.1)  # Return cannot run: Descend (AUTO.LAND)
    assert "No global position: LAND" in texts(h.received)
    # the estimate is frozen horizontally, the altitude (barometer) live
    x, y = latlon(*h.vehicle._frozen_ne)
    gpi = [m for m in h.run(2.0) if m.get_type() == "GLOBAL_POSITION_INT"]
    assert {(m.lat, m.lon) for m in gpi} == {(x, y)} and gpi[-1].relative_alt < gpi[0].relative_alt
    # no mode that needs a position, no goto
    r = h.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3)
    assert acked(r) == M.MAV_RESULT_TEMPORARILY_REJECTED and "Switching to HOLD is currently not available" in texts(h.received)
    x, y = latlon(5.0, 5.0)
    r = h.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, -1, 1, 0, math.nan, x, y, 5.0)
    assert acked(r) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert h.run_until(lambda: landed(h), timeout_s=30)
    # GPS back: the fix and the estimate return
    assert inject(h, GPS, OK) == M.MAV_RESULT_ACCEPTED
    assert last(h, "GPS_RAW_INT").fix_type == M.GPS_FIX_TYPE_3D_FIX and h.vehicle.failures == {}


@pytest.mark.parametrize("action, expect", [(1, "LAND"), (2, "ALT_HOLD")])
def test_ardupilot_gps_loss_ekf_failsafe(action, expect):
    h = make("ardupilot")
    assert h.vehicle.params.get("FS_EKF_ACTION") == 1
    set_param(h, "FS_EKF_ACTION", action)
    airborne(h)  # in GUIDED
    inject(h, GPS, OFF)
    h.run(4.5)
    assert mode(h) == "GUIDED"
    assert h.run_until(lambda: mode(h) == expect, timeout_s=1.0, step_s=0.1)
    assert f"EKF Failsafe: {expect}" in texts(h.received)
    r = h.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 5)  # LOITER
    assert acked(r) == M.MAV_RESULT_FAILED and "Mode change to LOITER failed: requires position" in texts(h.received)


def test_gps_degraded_accuracy_noise_and_px4_eph_threshold():
    h = make("px4")
    airborne(h)
    inject(h, GPS, WRONG)
    gps = last(h, "GPS_RAW_INT")
    assert (gps.fix_type, gps.satellites_visible, gps.eph, gps.epv, gps.h_acc, gps.v_acc) == (3, 6, 250, 400, 3000, 5000)
    xs = [m.x for m in h.run(10.0) if m.get_type() == "LOCAL_POSITION_NED"]
    assert 0.5 < statistics.pstdev(xs) < 1.6  # 1 m sigma, while the vehicle hovers still
    assert h.vehicle.position.north_m == 0.0 and mode(h) == "HOLD"  # flies on: 3 m < COM_POS_FS_EPH (5 m)
    assert h.vehicle.params.get("COM_POS_FS_EPH") == 5.0
    set_param(h, "COM_POS_FS_EPH", 2.0)
    assert h.run_until(lambda: mode(h) == "LAND", timeout_s=1.0, step_s=0.1)


# -------------------------------------------------------------------------- battery ---
def test_px4_battery_warning_by_default():
    h = make("px4")
    assert [h.vehicle.params.get(n) for n in ("COM_LOW_BAT_ACT", "BAT_LOW_THR", "BAT_CRIT_THR", "BAT_EMERGEN_THR")] == \
        pytest.approx([0, 0.15, 0.07, 0.05])
    airborne(h)
    inject(h, BATTERY, WRONG)
    bat = last(h, "BATTERY_STATUS", 3.0)
    assert bat.battery_remaining == 12 and bat.charge_state == M.MAV_BATTERY_CHARGE_STATE_LOW
    assert last(h, "SYS_STATUS").battery_remaining == 12
    assert "Low battery level! Return advised" in texts(h.received) and mode(h) == "HOLD"
    inject(h, BATTERY, OFF)  # critical, then emergency: with COM_LOW_BAT_ACT = 0 only warnings
    h.run(10.0)
    assert mode(h) == "HOLD" and "Emergency battery level!" in texts(h.received)


@pytest.mark.parametrize("action", [2, 3])
def test_px4_battery_failsafe_acts(action):
    h = make("px4")
    set_param(h, "COM_LOW_BAT_ACT", action)
    airborne(h)
    fly_mission(h, [(30.0, 0.0, 5.0)])
    h.run(3.0)
    inject(h, BATTERY, OFF)  # reads 6 %: critical
    h.run(0.5)
    assert mode(h) == ("RTL" if action == 3 else "LAND")
    assert h.run_until(lambda: mode(h) == "LAND", timeout_s=6.0, step_s=0.1)  # emergency (< 5 %) 5 s later: Land
    h.run(5.0)
    assert last(h, "BATTERY_STATUS", 2.5).charge_state == M.MAV_BATTERY_CHARGE_STATE_EMERGENCY


def test_ardupilot_battery_failsafe_by_charge_and_by_voltage():
    h = make("ardupilot")
    p = h.vehicle.params
    assert (p.get("BATT_FS_LOW_ACT"), p.get("BATT_FS_CRT_ACT"), p.get("BATT_LOW_VOLT"), p.get("BATT_LOW_TIMER"),
            p.get("BATT_CAPACITY")) == (0, 0, pytest.approx(10.5), 10, 3300)
    set_param(h, "BATT_FS_LOW_ACT", 2)  # RTL
    set_param(h, "BATT_LOW_MAH", 500)  # 12 % of 3300 mAh = 396 mAh remaining
    airborne(h)
    inject(h, BATTERY, WRONG)
    h.run(0.3)
    assert mode(h) == "RTL" and any(t.startswith("Battery 1 is low") for t in texts(h.received))
    h = make("ardupilot")
    set_param(h, "BATT_FS_CRT_ACT", 1)  # Land
    set_param(h, "BATT_CRT_VOLT", 14.25)  # 6 % reads 14.17 V
    airborne(h)
    inject(h, BATTERY, OFF)
    h.run(9.0)
    assert mode(h) == "GUIDED"  # BATT_LOW_TIMER: 10 s below the voltage first
    assert h.run_until(lambda: mode(h) == "LAND", timeout_s=2.0, step_s=0.1)
    assert last(h, "BATTERY_STATUS", 2.5).charge_state == M.MAV_BATTERY_CHARGE_STATE_CRITICAL


# --------------------------------------------------------------------- RC, datalink ---
def test_px4_rc_loss_returns_by_default_unless_excepted():
    h = make("px4")
    assert (h.vehicle.params.get("NAV_RCL_ACT"), h.vehicle.params.get("COM_RC_LOSS_T")) == (2, 0.5)
    airborne(h)
    inject(h, RC, OFF)
    h.run(0.4)
    assert mode(h) == "HOLD"
    assert h.run_until(lambda: mode(h) == "RTL", timeout_s=0.3, step_s=0.05)
    assert "Manual control lost: RTL" in texts(h.received)
    assert not last(h, "SYS_STATUS").onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
    h = make("px4")
    set_param(h, "COM_RCL_EXCEPT", 1)  # not in Mission
    airborne(h)
    fly_mission(h, [(20.0, 0.0, 5.0)])
    inject(h, RC, OFF)
    h.run(3.0)
    assert mode(h) == "MISSION"
    h = make("px4")  # lost before arming: PX4 ignores it until it is back
    inject(h, RC, OFF)
    airborne(h)
    h.run(3.0)
    assert mode(h) == "HOLD"


@pytest.mark.parametrize("value, expect", [(1, "RTL"), (3, "LAND"), (0, "GUIDED")])
def test_ardupilot_radio_failsafe(value, expect):
    h = make("ardupilot")
    assert (h.vehicle.params.get("FS_THR_ENABLE"), h.vehicle.params.get("RC_FS_TIMEOUT")) == (1, 1.0)
    set_param(h, "FS_THR_ENABLE", value)
    airborne(h)
    inject(h, RC, OFF)
    h.run(0.8)
    assert mode(h) == "GUIDED"
    h.run(0.5)
    assert mode(h) == expect
    inject(h, RC, OK)
    assert last(h, "SYS_STATUS").onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER


@pytest.mark.parametrize("autopilot, param, value, timeout", [("px4", "NAV_DLL_ACT", 2, 10.0), ("ardupilot", "FS_GCS_ENABLE", 1, 5.0)])
def test_datalink_loss_failsafe(autopilot, param, value, timeout):
    h = make(autopilot)
    assert h.vehicle.params.get(param) == 0  # off by default on both
    airborne(h)
    before = mode(h)
    assert inject(h, LINK, OFF) == M.MAV_RESULT_ACCEPTED  # (the ACK still goes out)
    assert h.run(2 * timeout) == [] and mode(h) == before  # silent, flying on, no action
    h = make(autopilot)
    set_param(h, param, value)
    airborne(h)
    inject(h, LINK, OFF)
    h.run(timeout - 0.5)
    assert mode(h) == before
    h.run(1.0)
    assert mode(h) == "RTL"
    assert h.run_until(lambda: landed(h), timeout_s=60)


def test_an_outage_is_a_datalink_loss_too():
    h = make("px4")
    set_param(h, "NAV_DLL_ACT", 3)  # Land
    airborne(h)
    h.vehicle.start_outage(h.now, 12.0)
    h.run(9.5)
    assert mode(h) == "HOLD"
    h.run(1.0)  # COM_DL_LOSS_T = 10 s of silence
    assert mode(h) == "LAND"


def test_motor_failure_crashes():
    h = make("ardupilot")
    airborne(h)
    assert inject(h, MOTOR, OFF) == M.MAV_RESULT_ACCEPTED
    assert h.vehicle.crashed and h.run(2.0) == []


# ---------------------------------------------------------- the mission's reaction ---
@pytest.mark.asyncio
async def test_gps_loss_lands_the_vehicle_and_the_mission_reallocates_its_task():
    """PX4 flavour: UAV 2 loses its GPS while it works. Its autopilot descends and lands
    (Descend, AUTO.LAND) and refuses gotos (TEMPORARILY_REJECTED, then DENIED once it has landed
    and disarmed); the adapter raises CommandRejected, the mission logs a vehicle error and the
    planner re-allocates the task. The vehicle still answers, so its robot rejoins and is
    refused again while it descends; once its autopilot has disarmed it on the ground the
    adapter says so (VehicleGrounded: ``grounded``) and the robot retires at once, lost for good
    (before, it was refused MAX_VEHICLE_ERRORS + 1 times: on ArduCopter SITL, whose LAND
    takes gotos without acting on them, each refusal was a 35 s goto time-out, and its held
    airspace stalled the others). UAV 1 builds the wall."""
    s = load_structure("gen:segments=2,layers=2,length=2")
    log = EventLog()
    speedup = 30.0
    cfg = MissionConfig(uavs=2, structure=s)
    # the default mission (deconflicted): the mock laid out by its plan's pads and spawns
    async with mission_fleet(cfg, speedup=speedup) as fleet:
        assigned = asyncio.Event()  # UAV 2 holds a task
        log.listeners.append(lambda rec: assigned.set() if rec["event"] == "assigned" and rec["uav"] == 2 else None)

        async def lose_gps() -> None:
            await assigned.wait()
            await asyncio.sleep(2.0 / speedup)
            assert fleet.vehicle(2).inject_failure(GPS, OFF, fleet.now_s()) == M.MAV_RESULT_ACCEPTED

        task = asyncio.ensure_future(lose_gps())
        r = await fly(cfg, fleet.connection_strings, origin=fleet.site_origin,
                      speedup=speedup, log=log)
        await task
        v2 = fleet.vehicle(2)
        assert r.complete and r.per_uav[1].lost and not r.per_uav[0].lost
        errors = [e for e in log if e["event"] == "vehicle_error" and e["uav"] == 2]
        # TEMPORARILY_REJECTED while it descends; DENIED if the first goto after the loss came
        # once it had landed (a busy machine: the descent is 0.15 s of wall time at 30x)
        assert len(errors) <= MAX_VEHICLE_ERRORS + 1
        if errors:
            assert re.search(r"rejected \(MAV_RESULT [12]\)", errors[0]["reason"]), errors[0]
        grounded = [e for e in log if e["event"] == "grounded" and e["uav"] == 2]
        assert len(grounded) == 1 and "disarmed by its autopilot in flight" in grounded[0]["reason"]
        assert any(e["event"] == "reallocated" and e["reason"] == "lost" for e in log)
        assert v2.kin.on_ground and not v2.armed and v2.failures == {GPS: OFF}
        order = [e["brick"] for e in log if e["event"] == "place_ok"]
        assert sorted(order) == sorted(b.id for b in s.bricks) and AssemblyGraph(s).is_order_valid(order)
        assert fleet.site.placed_brick_ids() == {b.id for b in s.bricks}

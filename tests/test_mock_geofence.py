"""The mock autopilot's geofence and rally points (issue 13): the pure geometry, the upload
checks, and the breach action of each flavour with its real parameters, sans-IO."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import common as M

from skymason.mock_autopilot import geofence as gf
from tests.mock_scenarios import (
    acked, airborne, circle, fly_mission, item, landed, make, mode, polygon, set_param, texts, upload,
)

SQUARE = [(-20.0, -20.0), (-20.0, 20.0), (20.0, 20.0), (20.0, -20.0)]  # around the spawn point (0, 0)


# ------------------------------------------------------------------------- geometry ---
def test_zones_inclusion_is_every_zone_exclusion_none_union_any():
    a = gf.Polygon(((0, 0), (0, 10), (10, 10), (10, 0)), inclusion=True)
    b = gf.Circle((10, 10), 5.0, inclusion=True)
    hole = gf.Circle((2, 2), 1.0, inclusion=False)
    fence = gf.Fence(zones=(a, b, hole))
    assert fence.contains(8, 8, 0)  # in both
    assert not fence.contains(5, 5, 0)  # in a, not in b: PX4 and ArduPilot want every inclusion zone
    assert gf.Fence(zones=(a, b), union=True).contains(5, 5, 0)  # ArduPilot FENCE_OPTIONS bit 1
    assert not fence.contains(2, 2, 0) and fence.breaches(2, 2, 0) == gf.BREACH_POLYGON
    assert gf.Fence().breaches(1e6, 1e6, 1e6) == 0 and not gf.Fence().active


def test_height_and_distance_limits_and_breach_distance():
    fence = gf.Fence(max_height_m=10.0, max_distance_m=30.0, home=(5.0, 0.0))
    assert fence.breaches(5, 29, 9.9) == 0
    assert fence.breaches(5, 30, 10.0) == gf.BREACH_ALTITUDE | gf.BREACH_CIRCLE  # at the limit is out (>=)
    assert fence.distance_outside(5, 40, 12) == pytest.approx(10.0)
    assert gf.breach_names(gf.BREACH_CIRCLE) == "Circle fence"


def test_monitor_reports_rising_edges_and_ardupilot_backup_fences():
    fence = gf.Fence(max_height_m=10.0)
    px4 = gf.FenceMonitor(backup=False)
    ap = gf.FenceMonitor(backup=True)
    heights = [5, 11, 15, 31, 32, 5, 12]
    assert [px4.update(fence, 0, 0, z, t) for t, z in enumerate(heights)] == [0, 1, 0, 0, 0, 0, 1]
    assert [ap.update(fence, 0, 0, z, t) for t, z in enumerate(heights)] == [0, 1, 0, 1, 0, 0, 1]  # 31 >= 11 + 20
    assert px4.count == 2 and ap.count == 3


def test_polygon_and_rally_lists_are_checked():
    class It:
        def __init__(self, command, p1=0.0, frame=M.MAV_FRAME_GLOBAL_INT, x=473977420, y=85455940):
            self.command, self.param1, self.frame, self.x, self.y, self.z = command, p1, frame, x, y, 0.0

    V = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
    assert gf.validate_fence_items([It(V, 3)] * 3) is None
    assert gf.validate_fence_items([It(V, 4)] * 3).result == M.MAV_MISSION_INVALID_PARAM1  # 3 of 4 vertices
    assert gf.validate_fence_items([It(V, 2)] * 2).result == M.MAV_MISSION_INVALID_PARAM1
    assert gf.validate_fence_items([It(M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 0.0)]).result == M.MAV_MISSION_INVALID_PARAM1
    assert gf.validate_fence_items([It(M.MAV_CMD_NAV_WAYPOINT)]).result == M.MAV_MISSION_UNSUPPORTED
    assert gf.validate_fence_items([It(M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 5, frame=M.MAV_FRAME_LOCAL_NED)]).result == \
        M.MAV_MISSION_UNSUPPORTED_FRAME
    assert gf.validate_fence_items([It(M.MAV_CMD_NAV_FENCE_RETURN_POINT)]) is None
    assert gf.validate_rally_items([It(M.MAV_CMD_NAV_RALLY_POINT)]) is None
    assert gf.validate_rally_items([It(M.MAV_CMD_NAV_WAYPOINT)]).result == M.MAV_MISSION_UNSUPPORTED


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_an_unusable_fence_upload_is_refused_and_the_old_one_kept(autopilot):
    h = make(autopilot)
    assert upload(h, M.MAV_MISSION_TYPE_FENCE, polygon(h, SQUARE)).type == M.MAV_MISSION_ACCEPTED
    bad = polygon(h, SQUARE)[:3]  # a 4-vertex polygon with 3 vertices
    ack = upload(h, M.MAV_MISSION_TYPE_FENCE, bad)
    assert ack.type == M.MAV_MISSION_INVALID_PARAM1 and ack.mission_type == M.MAV_MISSION_TYPE_FENCE
    assert any("polygon" in t for t in texts(h.received))
    assert len(h.vehicle.mission.lists[M.MAV_MISSION_TYPE_FENCE]) == 4
    wp = [item(h, 0, M.MAV_CMD_NAV_WAYPOINT, 0, 0, 5, mission_type=M.MAV_MISSION_TYPE_RALLY)]
    assert upload(h, M.MAV_MISSION_TYPE_RALLY, wp).type == M.MAV_MISSION_UNSUPPORTED
    for partial in (h.gcs.mission_write_partial_list_encode(1, 1, 0, 1, 1), h.gcs.mission_request_partial_list_encode(1, 1, 0, 1, 1)):
        [ack] = [m for m in h.send(partial) if m.get_type() == "MISSION_ACK"]
        assert ack.type == M.MAV_MISSION_UNSUPPORTED  # partial transfers: refused, not ignored


# ---------------------------------------------------------------------- enforcement ---
def _breach_by_mission(h, target=(40.0, 0.0, 5.0)):
    """Fly a mission out of the square fence; returns where the vehicle was when the mode changed."""
    fly_mission(h, [target])
    acted = h.run_until(lambda: mode(h) not in ("MISSION", "AUTO") or not h.vehicle.armed, timeout_s=60, step_s=0.05)
    assert acted, "the fence never acted"
    return h.vehicle.position


@pytest.mark.parametrize("gf_action, expect", [(2, "HOLD"), (3, "RTL"), (5, "LAND")])
def test_px4_polygon_breach_takes_gf_action(gf_action, expect):
    h = make("px4")
    assert h.vehicle.params.get("GF_ACTION") == 2  # PX4's default: Hold
    set_param(h, "GF_ACTION", gf_action)
    airborne(h)
    assert upload(h, M.MAV_MISSION_TYPE_FENCE, polygon(h, SQUARE)).type == M.MAV_MISSION_ACCEPTED
    p = _breach_by_mission(h)
    assert mode(h) == expect
    assert 19.9 <= p.north_m < 22.0  # acted at the boundary (20 m), at the tick after the crossing
    assert "Geofence violation: " + expect in texts(h.received)
    status = [m for m in h.received if m.get_type() == "FENCE_STATUS"]
    assert status and status[0].breach_status == 1 and status[0].breach_type == M.FENCE_BREACH_BOUNDARY
    hb = [m for m in h.run(1.0) if m.get_type() == "HEARTBEAT"][-1]
    assert hb.system_status == M.MAV_STATE_CRITICAL  # a failsafe holds the vehicle
    if expect == "HOLD":
        h.run(5.0)
        assert h.vehicle.position.north_m == pytest.approx(p.north_m, abs=0.01)  # stays
    else:
        assert h.run_until(lambda: landed(h), timeout_s=120)
        home_dist = math.hypot(h.vehicle.position.north_m, h.vehicle.position.east_m)
        assert home_dist < 0.05 if expect == "RTL" else home_dist > 19.0


def test_px4_terminate_and_warning_and_none():
    h = make("px4")
    set_param(h, "GF_ACTION", 4)
    airborne(h)
    upload(h, M.MAV_MISSION_TYPE_FENCE, polygon(h, SQUARE))
    _breach_by_mission(h)
    assert not h.vehicle.armed and h.vehicle.position.down_m == 0.0  # flight termination: it fell
    for action, said in ((1, True), (0, False)):
        h = make("px4")
        set_param(h, "GF_ACTION", action)
        airborne(h)
        upload(h, M.MAV_MISSION_TYPE_FENCE, polygon(h, SQUARE))
        fly_mission(h, [(40.0, 0.0, 5.0)])
        assert h.run_until(lambda: h.vehicle.position.north_m > 39.9, timeout_s=60)
        assert mode(h) == "MISSION" and ("Geofence violation" in texts(h.received)) is said


def test_px4_max_height_and_distance_parameters():
    h = make("px4")
    assert h.vehicle.params.get("GF_MAX_VER_DIST") == 0.0 and h.vehicle.params.get("GF_MAX_HOR_DIST") == 0.0
    set_param(h, "GF_MAX_VER_DIST", 4.0)
    set_param(h, "GF_ACTION", 3)
    airborne(h, alt=3.0)
    fly_mission(h, [(0.0, 0.0, 8.0)])  # climb through 4 m
    assert h.run_until(lambda: mode(h) == "RTL", timeout_s=30)
    assert 4.0 <= -h.vehicle.position.down_m < 5.0
    h = make("px4")
    set_param(h, "GF_MAX_HOR_DIST", 15.0)
    airborne(h)
    fly_mission(h, [(0.0, 30.0, 5.0)])
    assert h.run_until(lambda: mode(h) == "HOLD", timeout_s=30)
    assert 14.99 <= h.vehicle.position.east_m < 17.0


def test_px4_drops_a_zone_without_home_as_px4_does():
    h = make("px4")
    far = [(100.0, 100.0), (100.0, 120.0), (120.0, 120.0), (120.0, 100.0)]
    assert upload(h, M.MAV_MISSION_TYPE_FENCE, polygon(h, far)).type == M.MAV_MISSION_ACCEPTED
    h.run(0.5)
    airborne(h)
    assert "Geofence invalid, doesn't contain Home position" in texts(h.received)
    fly_mission(h, [(10.0, 0.0, 5.0)])
    assert h.run_until(lambda: h.vehicle.position.north_m > 9.9, timeout_s=30) and mode(h) == "MISSION"


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_a_goto_outside_the_fence_is_refused(autopilot):
    from tests.mock_scenarios import latlon

    h = make(autopilot)
    if autopilot == "ardupilot":
        set_param(h, "FENCE_ENABLE", 1)
    airborne(h)
    upload(h, M.MAV_MISSION_TYPE_FENCE, polygon(h, SQUARE))
    x, y = latlon(40.0, 0.0)
    ack = h.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, -1, 1, 0, math.nan, x, y, 5.0)
    assert acked(ack) == (M.MAV_RESULT_DENIED if autopilot == "px4" else M.MAV_RESULT_FAILED)
    x, y = latlon(10.0, 0.0)
    ack = h.command_int(M.MAV_CMD_DO_REPOSITION, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, -1, 1, 0, math.nan, x, y, 5.0)
    assert acked(ack) == M.MAV_RESULT_ACCEPTED


def test_ardupilot_fence_is_off_by_default_and_rtl_when_enabled():
    h = make("ardupilot")
    p = h.vehicle.params
    assert (p.get("FENCE_ENABLE"), p.get("FENCE_TYPE"), p.get("FENCE_ACTION"), p.get("FENCE_ALT_MAX"), p.get("FENCE_RADIUS")) == \
        (0, 7, 1, 100.0, 300.0)
    airborne(h)
    upload(h, M.MAV_MISSION_TYPE_FENCE, polygon(h, SQUARE))
    fly_mission(h, [(40.0, 0.0, 5.0)])
    assert h.run_until(lambda: h.vehicle.position.north_m > 39.9, timeout_s=60) and mode(h) == "AUTO"  # not enabled
    h = make("ardupilot")
    set_param(h, "FENCE_ENABLE", 1)
    airborne(h)
    upload(h, M.MAV_MISSION_TYPE_FENCE, polygon(h, SQUARE))
    _breach_by_mission(h)
    assert mode(h) == "RTL" and "Polygon fence breached: RTL" in texts(h.received)
    assert h.run_until(lambda: landed(h), timeout_s=120)
    assert math.hypot(h.vehicle.position.north_m, h.vehicle.position.east_m) < 0.05


@pytest.mark.parametrize("action, expect", [(2, "LAND"), (4, "BRAKE"), (3, "RTL"), (5, "LAND")])
def test_ardupilot_fence_actions(action, expect):
    h = make("ardupilot")
    set_param(h, "FENCE_ENABLE", 1)
    set_param(h, "FENCE_ACTION", action)
    airborne(h)
    upload(h, M.MAV_MISSION_TYPE_FENCE, [circle(h, 0, (0.0, 0.0), 15.0)])
    _breach_by_mission(h, (0.0, -30.0, 5.0))
    assert mode(h) == expect  # (3 and 5: no SmartRTL in the mock, it falls through as ArduCopter's does)


def test_ardupilot_altitude_and_circle_fences_with_backup():
    h = make("ardupilot")
    set_param(h, "FENCE_ENABLE", 1)
    set_param(h, "FENCE_ALT_MAX", 6.0)
    set_param(h, "FENCE_ACTION", 0)  # report only: the backup fence reports again 20 m further
    airborne(h, alt=3.0)
    fly_mission(h, [(0.0, 0.0, 30.0)])
    assert h.run_until(lambda: -h.vehicle.position.down_m > 29.9, timeout_s=60)
    assert texts(h.received).count("Max Alt fence breached") == 2  # at 6 m and at 26 m
    h = make("ardupilot")
    set_param(h, "FENCE_ENABLE", 1)
    set_param(h, "FENCE_RADIUS", 20.0)
    set_param(h, "FENCE_TYPE", 2)  # the circle only
    airborne(h)
    _breach_by_mission(h, (30.0, 0.0, 5.0))
    assert mode(h) == "RTL" and "Circle fence breached: RTL" in texts(h.received)


def test_ardupilot_refuses_arming_outside_its_fence():
    h = make("ardupilot", spawn=(50.0, 0.0, 0.0))
    set_param(h, "FENCE_ENABLE", 1)
    upload(h, M.MAV_MISSION_TYPE_FENCE, polygon(h, SQUARE))
    assert acked(h.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == M.MAV_RESULT_FAILED
    assert "Arm: Vehicle breaching Polygon fence" in texts(h.received)


def test_exclusion_zone_breach():
    h = make("px4")
    airborne(h)
    upload(h, M.MAV_MISSION_TYPE_FENCE, [circle(h, 0, (20.0, 0.0), 5.0, inclusion=False)])
    p = _breach_by_mission(h)
    assert mode(h) == "HOLD" and 15.0 <= p.north_m < 17.0


# ----------------------------------------------------------------------------- rally ---
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_rtl_lands_at_the_closest_rally_point(autopilot):
    h = make(autopilot)
    rally = [item(h, 0, M.MAV_CMD_NAV_RALLY_POINT, 30.0, 10.0, 5.0, mission_type=M.MAV_MISSION_TYPE_RALLY),
             item(h, 1, M.MAV_CMD_NAV_RALLY_POINT, -40.0, 0.0, 5.0, mission_type=M.MAV_MISSION_TYPE_RALLY)]
    assert upload(h, M.MAV_MISSION_TYPE_RALLY, rally).type == M.MAV_MISSION_ACCEPTED
    airborne(h)
    fly_mission(h, [(30.0, 0.0, 5.0)], rtl=True)
    assert h.run_until(lambda: landed(h), timeout_s=120)
    p = h.vehicle.position
    assert (p.north_m, p.east_m) == pytest.approx((30.0, 10.0), abs=0.05)


def test_home_is_closer_than_the_rally_point_unless_excluded():
    for include, expect in ((1, (0.0, 0.0)), (0, (30.0, 10.0))):
        h = make("ardupilot")
        set_param(h, "RALLY_INCL_HOME", include)
        upload(h, M.MAV_MISSION_TYPE_RALLY, [item(h, 0, M.MAV_CMD_NAV_RALLY_POINT, 30.0, 10.0, 5.0,
                                                  mission_type=M.MAV_MISSION_TYPE_RALLY)])
        airborne(h)
        assert acked(h.command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)) == M.MAV_RESULT_ACCEPTED
        assert h.run_until(lambda: landed(h), timeout_s=120)
        p = h.vehicle.position
        assert (p.north_m, p.east_m) == pytest.approx(expect, abs=0.05)

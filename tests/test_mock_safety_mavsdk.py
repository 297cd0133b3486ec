"""A MAVSDK user's geofence, rally point and failure-injection script against the mock (issue 13):
MAVSDK's Geofence, MissionRaw, Failure and Telemetry plugins, unchanged, over loopback UDP."""

from __future__ import annotations

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.failure import FailureAsync, FailureError, FailureType, FailureUnit
from mavsdk.asyncio.plugins.geofence import Circle, FenceType, GeofenceAsync, GeofenceData, Point, Polygon
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
from mavsdk.asyncio.plugins.mission_raw import MissionItem as RawItem, MissionRawAsync
from mavsdk.asyncio.plugins.telemetry import FixType, FlightMode, TelemetryAsync
from pymavlink.dialects.v20 import common as M

from skymason.mock_autopilot.fleet import SpawnLayout
from skymason.vehicles.geo import DEFAULT_HOME, ned_to_global
from tests.test_mock_autopilot_mavsdk import first


def point(n: float, e: float) -> Point:
    g = ned_to_global(DEFAULT_HOME, (n, e, 0.0))
    return Point(latitude_deg=g.lat_deg, longitude_deg=g.lon_deg)


def waypoint(n: float, e: float, alt: float) -> MissionItem:
    p = point(n, e)
    return MissionItem(latitude_deg=p.latitude_deg, longitude_deg=p.longitude_deg, relative_altitude_m=alt, speed_m_s=2.0,
                       is_fly_through=False, acceptance_radius_m=0.3, yaw_deg=float("nan"),
                       vehicle_action=MissionItem.VehicleAction.NONE)


async def connect(fleet):
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    await m.__aenter__()
    await m.add_any_connection(fleet.mavsdk_connection_strings[0])
    system = await m.first_autopilot(timeout_s=10.0)
    assert system is not None
    tel = TelemetryAsync(system)
    await first(tel.subscribe_health(), lambda h: h.is_global_position_ok and h.is_home_position_ok and h.is_armable, 10)
    return m, system, tel


@pytest.mark.asyncio
async def test_mavsdk_geofence_is_enforced_and_gps_failure_lands(mock_fleet):
    fleet = await mock_fleet(1, speedup=10, spawn=SpawnLayout(0.0, 0.0), allow_fault_injection=True)
    m, system, tel = await connect(fleet)
    try:
        action, fence, mission, failure = ActionAsync(system), GeofenceAsync(system), MissionAsync(system), FailureAsync(system)
        square = Polygon(points=[point(-20, -20), point(-20, 20), point(20, 20), point(20, -20)], fence_type=FenceType.INCLUSION)
        no_go = Circle(point=point(0.0, -15.0), radius=3.0, fence_type=FenceType.EXCLUSION)
        await fence.upload_geofence(GeofenceData(polygons=[square], circles=[no_go]))
        assert len(fleet.vehicle(1).mission.lists[M.MAV_MISSION_TYPE_FENCE]) == 5
        await action.arm()
        await action.takeoff()
        await first(tel.subscribe_position(), lambda p: p.relative_altitude_m > 2.4, 15)
        await mission.upload_mission(MissionPlan([waypoint(40.0, 0.0, 3.0)]))
        await mission.start_mission()
        assert await first(tel.subscribe_flight_mode(), lambda f: f == FlightMode.HOLD, 30) == FlightMode.HOLD  # GF_ACTION 2
        assert 19.9 <= fleet.vehicle(1).position.north_m < 22.0

        # GPS off: no fix, and PX4's failsafe descends (AUTO.LAND) once EKF2_NOAID_TOUT has passed
        await failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0)
        gps = await first(tel.subscribe_gps_info(), lambda g: g.fix_type == FixType.NO_GPS, 5)
        assert gps.num_satellites == 0
        assert await first(tel.subscribe_flight_mode(), lambda f: f == FlightMode.LAND, 10) == FlightMode.LAND
        with pytest.raises(FailureError) as refused:
            await failure.inject(FailureUnit.SENSOR_BARO, FailureType.OFF, 0)
        assert "UNSUPPORTED" in str(refused.value).upper()
        assert not await first(tel.subscribe_armed(), lambda a: not a, 20)
    finally:
        await m.__aexit__(None, None, None)


@pytest.mark.asyncio
async def test_mavsdk_rally_point_is_where_rtl_lands(mock_fleet):
    fleet = await mock_fleet(1, speedup=10, spawn=SpawnLayout(0.0, 0.0))
    m, system, tel = await connect(fleet)
    try:
        action, raw = ActionAsync(system), MissionRawAsync(system)
        g = ned_to_global(DEFAULT_HOME, (12.0, 6.0, 0.0))
        rally = RawItem(seq=0, frame=M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=M.MAV_CMD_NAV_RALLY_POINT, current=0,
                        autocontinue=1, param1=0, param2=0, param3=0, param4=0, x=round(g.lat_deg * 1e7),
                        y=round(g.lon_deg * 1e7), z=5.0, mission_type=M.MAV_MISSION_TYPE_RALLY)
        await raw.upload_rally_points([rally])
        assert len(fleet.vehicle(1).mission.lists[M.MAV_MISSION_TYPE_RALLY]) == 1
        await action.arm()
        await action.takeoff()
        await first(tel.subscribe_position(), lambda p: p.relative_altitude_m > 2.4, 15)
        g = ned_to_global(DEFAULT_HOME, (10.0, 10.0, -3.0))
        await action.goto_location(g.lat_deg, g.lon_deg, g.alt_m, 0.0)
        v = fleet.vehicle(1)
        await first(tel.subscribe_position_velocity_ned(), lambda p: p.position.north_m > 9.9 and p.position.east_m > 9.9, 20)
        await action.return_to_launch()
        assert await first(tel.subscribe_flight_mode(), lambda f: f == FlightMode.RETURN_TO_LAUNCH, 5)
        assert not await first(tel.subscribe_armed(), lambda a: not a, 30)
        assert (v.position.north_m, v.position.east_m) == pytest.approx((12.0, 6.0), abs=0.05)
    finally:
        await m.__aexit__(None, None, None)

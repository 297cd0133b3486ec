"""MAVSDK 4 (the native binding, ``mavsdk.asyncio``) drives the mock unchanged."""

from __future__ import annotations

import asyncio
import math

import pytest

from skymason.mock_autopilot.fleet import SpawnLayout
from skymason.vehicles.geo import DEFAULT_HOME, ned_to_global
from skymason.mock_autopilot.site import Site, SiteSlot


from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.gripper import GripperAsync, GripperError  # noqa: E402
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402


async def first(agen, predicate, timeout: float):
    async def run():
        async for x in agen:
            if predicate(x):
                return x
    try:
        return await asyncio.wait_for(run(), timeout)
    finally:
        await agen.aclose()


async def goto_local(action: ActionAsync, fleet, n: float, e: float, d: float, timeout: float = 20.0) -> None:
    g = ned_to_global(DEFAULT_HOME, (n, e, d))
    await action.goto_location(g.lat_deg, g.lon_deg, g.alt_m, 0.0)
    v = fleet.vehicle(1)
    end = asyncio.get_running_loop().time() + timeout
    while math.dist(tuple(v.position), (n, e, d)) > 0.02:
        assert asyncio.get_running_loop().time() < end, f"UAV did not reach {(n, e, d)}: at {v.position}"
        await asyncio.sleep(0.05)


@pytest.mark.asyncio
async def test_mavsdk_connect_health_arm_takeoff_goto_gripper_mission(mock_fleet):
    site = Site([SiteSlot(7, 2.0, 1.0, -0.1)], (-2.0, 0.0, 0.0))
    fleet = await mock_fleet(1, site=site, speedup=10, spawn=SpawnLayout(0.0, 0.0))
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as m:
        await m.add_any_connection(fleet.mavsdk_connection_strings[0])
        system = await m.first_autopilot(timeout_s=10.0)
        assert system is not None and await system.get_system_id() == 1
        tel, action = TelemetryAsync(system), ActionAsync(system)
        gripper, mission, param = GripperAsync(system), MissionAsync(system), ParamAsync(system)

        h = await first(tel.subscribe_health(), lambda h: h.is_global_position_ok and h.is_home_position_ok and h.is_armable, 10)
        assert h.is_gyrometer_calibration_ok and h.is_accelerometer_calibration_ok and h.is_magnetometer_calibration_ok
        assert h.is_local_position_ok
        assert await first(tel.subscribe_health_all_ok(), bool, 10)
        home = await first(tel.subscribe_home(), lambda p: True, 10)
        assert home.latitude_deg == pytest.approx(DEFAULT_HOME.lat_deg) and home.absolute_altitude_m == pytest.approx(488.0)

        # parameters: MAVSDK's takeoff altitude is PX4's MIS_TAKEOFF_ALT
        assert await param.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(2.5)
        await action.set_takeoff_altitude(3.0)
        assert fleet.vehicle(1).params.get("MIS_TAKEOFF_ALT") == pytest.approx(3.0)
        assert await param.get_param_int("MAV_SYS_ID") == 1

        await action.arm()
        assert await first(tel.subscribe_armed(), bool, 5)
        await action.takeoff()
        pos = await first(tel.subscribe_position(), lambda p: p.relative_altitude_m > 2.95, 15)
        assert pos.relative_altitude_m == pytest.approx(3.0, abs=0.05)
        assert await first(tel.subscribe_in_air(), bool, 5)

        # pick at the stock, place over the slot
        await goto_local(action, fleet, -2.0, 0.0, -0.3)
        await gripper.grab(1)
        assert fleet.vehicle(1).holding_brick
        await goto_local(action, fleet, 2.0, 1.0, -0.2)
        await gripper.release(1)
        assert site.placed_brick_ids() == {7} and not fleet.vehicle(1).holding_brick
        with pytest.raises(GripperError):
            await gripper.release(1)  # nothing held: DENIED

        # mission: upload, start (PX4: switch to Mission mode), finish
        def wp(n, e, alt):
            g = ned_to_global(DEFAULT_HOME, (n, e, 0.0))
            return MissionItem(latitude_deg=g.lat_deg, longitude_deg=g.lon_deg, relative_altitude_m=alt, speed_m_s=2.0,
                               is_fly_through=False, acceptance_radius_m=0.3, yaw_deg=float("nan"),
                               vehicle_action=MissionItem.VehicleAction.NONE)

        await mission.upload_mission(MissionPlan([wp(4.0, 0.0, 3.0), wp(4.0, 4.0, 2.0), wp(0.0, 0.0, 3.0)]))
        assert len(fleet.vehicle(1).mission.items) >= 3
        await mission.start_mission()
        progress = await first(mission.subscribe_mission_progress(), lambda p: p.current == p.total == 3, 30)
        assert progress.total == 3
        deadline = asyncio.get_running_loop().time() + 10
        while not await mission.is_mission_finished():
            assert asyncio.get_running_loop().time() < deadline
            await asyncio.sleep(0.1)
        assert fleet.vehicle(1).position == pytest.approx((0.0, 0.0, -3.0), abs=0.35)
        downloaded = await mission.download_mission()
        assert len(downloaded.mission_items) == 3

        await action.land()
        assert not await first(tel.subscribe_armed(), lambda a: not a, 20)


@pytest.mark.asyncio
async def test_mavsdk_with_ardupilot_flavour(mock_fleet):
    fleet = await mock_fleet(2, autopilot="ardupilot", speedup=10, shared_port=True)
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as m:
        await m.add_any_connection(fleet.mavsdk_connection_strings[0])
        system = await m.first_autopilot(timeout_s=10.0)
        assert system is not None
        sysid = await system.get_system_id()
        tel, action = TelemetryAsync(system), ActionAsync(system)
        await first(tel.subscribe_health(), lambda h: h.is_global_position_ok and h.is_home_position_ok and h.is_armable, 10)
        await action.arm()
        await action.takeoff()  # MAVSDK switches to GUIDED itself
        v = fleet.vehicle(sysid)
        assert v.mode.name == "GUIDED"
        await goto_local_uav(action, v, 5.0, 0.0, -3.0)
        assert not fleet.vehicle(3 - sysid).armed  # the other vehicle on the shared port is untouched


async def goto_local_uav(action: ActionAsync, v, n: float, e: float, d: float, timeout: float = 20.0) -> None:
    g = ned_to_global(DEFAULT_HOME, (n, e, d))
    await action.goto_location(g.lat_deg, g.lon_deg, g.alt_m, 0.0)
    end = asyncio.get_running_loop().time() + timeout
    while math.dist(tuple(v.position), (n, e, d)) > 0.05:
        assert asyncio.get_running_loop().time() < end, f"UAV did not reach {(n, e, d)}: at {v.position}"
        await asyncio.sleep(0.05)

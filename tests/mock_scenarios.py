"""Sans-IO scenarios shared by the geofence, failure, mode and parameter tests of the mock
autopilot: a vehicle in a :class:`VehicleHarness`, take-off, list uploads, missions."""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import common as M

from skymason.mock_autopilot.testing import VehicleHarness
from skymason.mock_autopilot.vehicle import MockVehicle, VehicleConfig
from skymason.vehicles.geo import DEFAULT_HOME, ned_to_global

FLAVOURS = ("px4", "ardupilot")


def make(autopilot: str = "px4", *, spawn: tuple[float, float, float] = (0.0, 0.0, 0.0), **kw: Any) -> VehicleHarness:
    kw.setdefault("allow_fault_injection", True)
    h = VehicleHarness(MockVehicle(VehicleConfig(1, autopilot=autopilot, spawn=spawn, **kw)))
    h.run(1.0)
    return h


def acked(ack: Any) -> int:
    assert ack is not None, "no COMMAND_ACK"
    return int(ack.result)


def mode(h: VehicleHarness) -> str:
    return h.vehicle.mode.name


def texts(msgs: list[Any]) -> list[str]:
    return [m.text for m in msgs if m.get_type() == "STATUSTEXT"]


def set_param(h: VehicleHarness, name: str, value: float) -> float:
    """PARAM_SET (C-cast / bytewise as the flavour wants); returns the value read back."""
    v = h.vehicle
    spec = v.params.specs[v.params.index_of(name)]
    wire = value
    if spec.ptype != M.MAV_PARAM_TYPE_REAL32 and v.params.bytewise:
        import struct
        wire = struct.unpack("<f", struct.pack("<i", int(value)))[0]
    h.send(h.gcs.param_set_encode(v.system_id, 1, name.encode(), wire, spec.ptype))
    return v.params.get(name)


def airborne(h: VehicleHarness, alt: float = 5.0) -> None:
    """Arm and take off to ``alt`` metres (PX4: Takeoff then Hold; ArduPilot: GUIDED)."""
    assert acked(h.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == M.MAV_RESULT_ACCEPTED
    if h.vehicle.px4:
        r = h.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, DEFAULT_HOME.alt_m + alt)
    else:
        assert acked(h.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)) == 0
        r = h.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt)
    assert acked(r) == M.MAV_RESULT_ACCEPTED
    assert h.run_until(lambda: h.vehicle.position.down_m <= -alt + 0.01, timeout_s=60)
    h.run(0.5)


def latlon(n: float, e: float) -> tuple[int, int]:
    g = ned_to_global(DEFAULT_HOME, (n, e, 0.0))
    return round(g.lat_deg * 1e7), round(g.lon_deg * 1e7)


def item(h: VehicleHarness, seq: int, command: int, n: float, e: float, z: float = 0.0, *, p1: float = 0.0,
         mission_type: int = M.MAV_MISSION_TYPE_MISSION, frame: int = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) -> Any:
    x, y = latlon(n, e)
    return h.gcs.mission_item_int_encode(h.vehicle.system_id, 1, seq, frame, command, 0, 1, p1, 0, 0, math.nan,
                                         x, y, z, mission_type)


def upload(h: VehicleHarness, mission_type: int, items: list[Any]) -> Any:
    """Upload ``items`` as one list of ``mission_type``; returns the final MISSION_ACK."""
    replies = h.send(h.gcs.mission_count_encode(h.vehicle.system_id, 1, len(items), mission_type))
    for _ in range(len(items) + 1):
        ack = next((m for m in replies if m.get_type() == "MISSION_ACK"), None)
        if ack is not None:
            return ack
        req = next(m for m in replies if m.get_type() == "MISSION_REQUEST_INT")
        replies = h.send(items[req.seq])
    raise AssertionError("no MISSION_ACK")


def polygon(h: VehicleHarness, corners: list[tuple[float, float]], *, inclusion: bool = True, first_seq: int = 0) -> list[Any]:
    cmd = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION if inclusion else M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
    return [item(h, first_seq + i, cmd, n, e, p1=len(corners), mission_type=M.MAV_MISSION_TYPE_FENCE)
            for i, (n, e) in enumerate(corners)]


def circle(h: VehicleHarness, seq: int, centre: tuple[float, float], radius: float, *, inclusion: bool = True) -> Any:
    cmd = M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION if inclusion else M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
    return item(h, seq, cmd, *centre, p1=radius, mission_type=M.MAV_MISSION_TYPE_FENCE)


def fly_mission(h: VehicleHarness, waypoints: list[tuple[float, float, float]], *, rtl: bool = False,
                land: bool = False) -> None:
    """Upload waypoints (north, east, height) [+ RTL or LAND] and start the mission (the vehicle is airborne)."""
    items = []
    if not h.vehicle.px4:  # ArduPilot: item 0 is home
        items.append(item(h, 0, M.MAV_CMD_NAV_WAYPOINT, 0.0, 0.0, 0.0))
    for n, e, z in waypoints:
        items.append(item(h, len(items), M.MAV_CMD_NAV_WAYPOINT, n, e, z))
    if rtl:
        items.append(item(h, len(items), M.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0.0, 0.0, 0.0))
    if land:
        n, e, _ = waypoints[-1]
        items.append(item(h, len(items), M.MAV_CMD_NAV_LAND, n, e, 0.0))
    assert upload(h, M.MAV_MISSION_TYPE_MISSION, items).type == M.MAV_MISSION_ACCEPTED
    assert acked(h.command(M.MAV_CMD_MISSION_START, 0, 0)) == M.MAV_RESULT_ACCEPTED


def landed(h: VehicleHarness) -> bool:
    return not h.vehicle.armed and h.vehicle.kin.on_ground

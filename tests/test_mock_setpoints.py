"""Issue 13: every setpoint the mock accepts, it flies; what it does not fly, it says so.

Two levels:
- MAVSDK 4's Offboard and ManualControl plugins over UDP loopback (speed-up 10), table-driven:
  each supported setpoint type moves the vehicle as commanded, seen in MAVSDK's telemetry; each
  unsupported one is answered by a STATUSTEXT the client sees.
- pymavlink messages into the sans-IO vehicle (:class:`VehicleHarness`): body frames, limits,
  exactness for any time step, attitude targets, MANUAL_CONTROL on PX4 and ArduPilot, timeouts
  and the rate-limited refusals.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from dataclasses import dataclass
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as M

from skymason.mock_autopilot.fleet import SpawnLayout
from skymason.mock_autopilot.testing import VehicleHarness
from skymason.mock_autopilot.vehicle import MockVehicle, VehicleConfig
from skymason.vehicles.geo import DEFAULT_HOME, ned_to_global

pytest.importorskip("mavsdk")

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.manual_control import ManualControlAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import (  # noqa: E402
    AccelerationNed,
    ActuatorControl,
    ActuatorControlGroup,
    Attitude,
    AttitudeRate,
    OffboardAsync,
    PositionGlobalYaw,
    PositionNedYaw,
    VelocityBodyYawspeed,
    VelocityNedYaw,
)
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402

SPEEDUP = 10.0
ALT = 2.5  # MIS_TAKEOFF_ALT: the take-off height of every MAVSDK case


# ====================================================================== MAVSDK ======
class Recorder:
    """MAVSDK telemetry as the client sees it: LOCAL_POSITION_NED samples stamped with the sim
    time they arrived at, ATTITUDE (arrival time and the vehicle's own stamp) and STATUSTEXT."""

    def __init__(self, fleet: Any, tel: TelemetryAsync):
        self.fleet, self.tel = fleet, tel
        self.pos: list[tuple[float, Any]] = []
        self.att: list[tuple[float, Any]] = []
        self.texts: list[str] = []
        self._tasks: list[asyncio.Task[None]] = []

    async def _collect(self, gen: Any, sink: Callable[[Any], None]) -> None:
        async for x in gen:
            sink(x)

    def start(self) -> None:
        t = self.tel
        self._tasks = [
            asyncio.ensure_future(self._collect(t.subscribe_position_velocity_ned(),
                                                lambda pv: self.pos.append((self.fleet.now_s(), pv)))),
            asyncio.ensure_future(self._collect(t.subscribe_attitude_euler(),
                                                lambda a: self.att.append((self.fleet.now_s(), a)))),
            asyncio.ensure_future(self._collect(t.subscribe_status_text(), lambda s: self.texts.append(s.text))),
        ]

    async def stop(self) -> None:
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)

    def ned(self) -> tuple[float, float, float]:
        p = self.pos[-1][1].position
        return (p.north_m, p.east_m, p.down_m)

    def window(self, since_s: float) -> list[tuple[float, Any]]:
        return [(t, pv) for t, pv in self.pos if t >= since_s]

    async def wait(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
        end = asyncio.get_running_loop().time() + timeout_s
        while not predicate():
            if asyncio.get_running_loop().time() > end:
                here = self.ned() if self.pos else None
                raise AssertionError(f"timed out waiting for {what}; at {here}, STATUSTEXT {self.texts[-5:]}")
            await asyncio.sleep(0.02)


@dataclass
class Flight:
    fleet: Any
    system: Any
    action: ActionAsync
    offboard: OffboardAsync
    rec: Recorder


async def airborne(mock_fleet: Any, m: Mavsdk) -> Flight:
    """A PX4-flavoured mock at (0, 0) (speed-up 10), connected, armed and at ``ALT`` in Hold."""
    fleet = await mock_fleet(1, speedup=SPEEDUP, spawn=SpawnLayout(0.0, 0.0))
    await m.add_any_connection(fleet.mavsdk_connection_strings[0])
    system = await m.first_autopilot(timeout_s=10.0)
    assert system is not None
    tel = TelemetryAsync(system)
    rec = Recorder(fleet, tel)
    rec.start()
    action = ActionAsync(system)
    await rec.wait(lambda: bool(rec.pos), 5.0, "telemetry")
    await action.arm()
    await action.takeoff()
    await rec.wait(lambda: rec.ned()[2] < -ALT + 0.02 and fleet.vehicle(1).mode.name == "HOLD", 10.0, "take-off")
    return Flight(fleet, system, action, OffboardAsync(system), rec)



@asynccontextmanager
async def flying(mock_fleet: Any) -> AsyncIterator[Flight]:
    """A ground station connected to a mock in the air (:func:`airborne`); its telemetry
    recorder is stopped afterwards."""
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as m:
        f = await airborne(mock_fleet, m)
        try:
            yield f
        finally:
            await f.rec.stop()

@dataclass(frozen=True)
class Case:
    """One Offboard setpoint type: ``send`` sets it (MAVSDK then streams it at 20 Hz); the
    expectation is a position to reach (``target``, ``yaw_deg``), a velocity held in NED
    (``velocity``), an acceleration (``accel``) or a yaw rate (``yaw_rate_deg_s``)."""

    name: str
    send: Callable[[OffboardAsync], Awaitable[Any]]
    yaw0_deg: float = 0.0  # heading of the hold setpoint Offboard starts on
    target: tuple[float, float, float] | None = None
    yaw_deg: float | None = None
    velocity: tuple[float, float, float] | None = None
    accel: tuple[float, float, float] | None = None
    yaw_rate_deg_s: float | None = None
    attitude_deg: tuple[float, float] | None = None  # (roll, pitch) reported while flying


def _global(n: float, e: float) -> tuple[float, float]:
    g = ned_to_global(DEFAULT_HOME, (n, e, 0.0))
    return g.lat_deg, g.lon_deg


_REL = PositionGlobalYaw.AltitudeType.REL_HOME
_AMSL = PositionGlobalYaw.AltitudeType.AMSL
SUPPORTED = [
    Case("position_ned", lambda o: o.set_position_ned(PositionNedYaw(4.0, -3.0, -4.0, 45.0)),
         target=(4.0, -3.0, -4.0), yaw_deg=45.0),
    Case("position_global_rel_home", lambda o: o.set_position_global(PositionGlobalYaw(*_global(-3.0, 2.0), 4.0, 0.0, _REL)),
         target=(-3.0, 2.0, -4.0)),
    Case("position_global_amsl", lambda o: o.set_position_global(
        PositionGlobalYaw(*_global(2.0, 2.0), DEFAULT_HOME.alt_m + 3.0, -90.0, _AMSL)), target=(2.0, 2.0, -3.0), yaw_deg=-90.0),
    Case("position_velocity_ned", lambda o: o.set_position_velocity_ned(PositionNedYaw(3.0, 3.0, -3.5, 0.0),
                                                                        VelocityNedYaw(1.0, 1.0, -0.5, 0.0)),
         target=(3.0, 3.0, -3.5)),
    Case("position_velocity_acceleration_ned", lambda o: o.set_position_velocity_acceleration_ned(
        PositionNedYaw(-2.0, 4.0, -2.0, 0.0), VelocityNedYaw(0.0, 1.0, 0.0, 0.0), AccelerationNed(0.0, 0.5, 0.0)),
         target=(-2.0, 4.0, -2.0)),
    Case("velocity_ned", lambda o: o.set_velocity_ned(VelocityNedYaw(1.5, -1.0, -0.5, 0.0)), velocity=(1.5, -1.0, -0.5)),
    Case("velocity_body", lambda o: o.set_velocity_body(VelocityBodyYawspeed(1.0, 0.5, 0.0, 0.0)), yaw0_deg=90.0,
         velocity=(-0.5, 1.0, 0.0)),  # facing east: forward is east, right is south
    Case("velocity_body_yawspeed", lambda o: o.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 30.0)),
         velocity=(0.0, 0.0, 0.0), yaw_rate_deg_s=30.0),
    Case("acceleration_ned", lambda o: o.set_acceleration_ned(AccelerationNed(0.5, 0.0, 0.0)), accel=(0.5, 0.0, 0.0)),
    Case("attitude_pitch_thrust", lambda o: o.set_attitude(Attitude(0.0, -6.0, 0.0, 0.7)),
         velocity=(2.0, 0.0, -0.4), attitude_deg=(0.0, -6.0)),  # 3 degrees of tilt per m/s; thrust 0.5 hovers
    Case("attitude_roll_heading", lambda o: o.set_attitude(Attitude(4.5, 0.0, 90.0, 0.5)),
         velocity=(-1.5, 0.0, 0.0), yaw_deg=90.0),  # rolled right while facing east: south
    Case("attitude_rate", lambda o: o.set_attitude_rate(AttitudeRate(0.0, 0.0, -30.0, 0.5)),
         velocity=(0.0, 0.0, 0.0), yaw_rate_deg_s=-30.0),
]


def _unwrap_deg(values: list[float]) -> list[float]:
    out = [values[0]]
    for v in values[1:]:
        out.append(out[-1] + (v - out[-1] + 180.0) % 360.0 - 180.0)
    return out


@pytest.mark.asyncio
@pytest.mark.parametrize("case", SUPPORTED, ids=lambda c: c.name)
async def test_mavsdk_offboard_setpoint_is_flown(mock_fleet, case: Case):
    async with flying(mock_fleet) as f:
        rec, off, v = f.rec, f.offboard, f.fleet.vehicle(1)
        await off.set_position_ned(PositionNedYaw(0.0, 0.0, -ALT, case.yaw0_deg))  # MAVSDK: a setpoint before start
        await off.start()
        assert await off.is_active() and v.mode.name == "OFFBOARD"
        await rec.wait(lambda: bool(rec.att) and abs((rec.att[-1][1].yaw_deg - case.yaw0_deg + 180) % 360 - 180) < 0.5,
                       5.0, "the initial heading")
        start = rec.ned()
        await case.send(off)
        if case.target is not None:
            await rec.wait(lambda: math.dist(rec.ned(), case.target) < 0.03, 10.0, f"{case.target}")
            if case.yaw_deg is not None:
                await rec.wait(lambda: abs(rec.att[-1][1].yaw_deg - case.yaw_deg) < 0.5, 3.0, "the heading")
            return
        t_set = f.fleet.now_s()
        await asyncio.sleep(1.0 / SPEEDUP)  # 1 s sim: the setpoint is flown
        t_a = f.fleet.now_s()
        await asyncio.sleep(4.0 / SPEEDUP)  # a 4 s sim window
        win = rec.window(t_a)
        att = [a for t, a in rec.att if t >= t_a]
        assert len(win) >= 8, "LOCAL_POSITION_NED stream"
        (t0, p0), (t1, p1) = win[0], win[-1]
        dt = t1 - t0
        moved = tuple(b - a for a, b in zip((p0.position.north_m, p0.position.east_m, p0.position.down_m),
                                            (p1.position.north_m, p1.position.east_m, p1.position.down_m)))
        if case.velocity is not None:
            for pv in (pv for _, pv in win):  # the reported velocity is the commanded one
                got = (pv.velocity.north_m_s, pv.velocity.east_m_s, pv.velocity.down_m_s)
                assert got == pytest.approx(case.velocity, abs=0.02), f"velocity {got}"
            want = tuple(c * dt for c in case.velocity)
            assert math.dist(moved, want) <= 0.1 * math.hypot(*want) + 0.1, f"moved {moved} in {dt:.2f} s, wanted {want}"
        if case.accel is not None:
            v0 = (p0.velocity.north_m_s, p0.velocity.east_m_s, p0.velocity.down_m_s)
            v1 = (p1.velocity.north_m_s, p1.velocity.east_m_s, p1.velocity.down_m_s)
            rate = tuple((b - a) / dt for a, b in zip(v0, v1))
            assert rate == pytest.approx(case.accel, abs=0.12), f"acceleration {rate}"
            assert v1[0] == pytest.approx(case.accel[0] * (t1 - t_set), abs=0.6)  # from rest at the setpoint (2 Hz sim)
            assert moved[0] > 0 and abs(moved[1]) < 0.05 and abs(moved[2]) < 0.05
        if case.yaw_rate_deg_s is not None:
            yaws = _unwrap_deg([a.yaw_deg for a in att])
            span_s = (att[-1].timestamp_us - att[0].timestamp_us) / 1e6
            assert span_s > 2.0
            assert (yaws[-1] - yaws[0]) / span_s == pytest.approx(case.yaw_rate_deg_s, rel=0.05)
        if case.yaw_deg is not None:
            assert att[-1].yaw_deg == pytest.approx(case.yaw_deg, abs=0.5)
        if case.attitude_deg is not None:
            assert (att[-1].roll_deg, att[-1].pitch_deg) == pytest.approx(case.attitude_deg, abs=0.1)
        assert math.dist(start, rec.ned()) > 0.5 or case.velocity == (0.0, 0.0, 0.0)


@pytest.mark.asyncio
async def test_mavsdk_actuator_control_is_refused_with_a_statustext(mock_fleet):
    async with flying(mock_fleet) as f:
        rec, off = f.rec, f.offboard
        await off.set_position_ned(PositionNedYaw(0.0, 0.0, -ALT, 0.0))
        await off.start()
        start = rec.ned()
        await off.set_actuator_control(ActuatorControl([ActuatorControlGroup([0.2] * 8)]))
        await rec.wait(lambda: "Actuator control not supported" in rec.texts, 5.0, "the refusal")
        await asyncio.sleep(3.0 / SPEEDUP)
        assert math.dist(start[:2], rec.ned()[:2]) < 0.01  # (horizontally: the take-off may still be climbing)
        n = rec.texts.count("Actuator control not supported")
        assert 1 <= n <= 5  # streamed at 20 Hz wall (2 Hz sim) for ~4 s sim: once per sim second, not per message


@pytest.mark.asyncio
async def test_mavsdk_setpoint_before_offboard_is_held_and_said(mock_fleet):
    async with flying(mock_fleet) as f:
        rec, off = f.rec, f.offboard
        start = rec.ned()
        await off.set_velocity_ned(VelocityNedYaw(0.0, 1.0, 0.0, 0.0))
        await rec.wait(lambda: "Setpoint held for OFFBOARD: mode HOLD" in rec.texts, 5.0, "the STATUSTEXT")
        await asyncio.sleep(2.0 / SPEEDUP)
        # Hold does not fly setpoints (horizontally: the take-off's last centimetres of climb may
        # still be under way when start is read)
        assert math.dist(start[:2], rec.ned()[:2]) < 0.01
        await off.start()  # then Offboard flies the streamed one
        await rec.wait(lambda: rec.ned()[1] > start[1] + 1.0, 5.0, "motion east")


@pytest.mark.asyncio
async def test_mavsdk_manual_control_in_position_mode_moves_the_vehicle(mock_fleet):
    async with flying(mock_fleet) as f:
        rec, v = f.rec, f.fleet.vehicle(1)
        manual = ManualControlAsync(f.system)
        sticks = [0.0, 0.0, 0.5, 0.0]  # x forward, y right, z throttle (0.5 holds), r yaw

        async def stream() -> None:  # 20 Hz wall, as a joystick would
            while True:
                await manual.set_manual_control_input(*sticks)
                await asyncio.sleep(0.05)

        task = asyncio.ensure_future(stream())
        try:
            await asyncio.sleep(0.2)
            assert not [t for t in rec.texts if t.startswith("Manual control")]  # centred sticks in Hold: nothing to say
            sticks[0] = 1.0
            await rec.wait(lambda: "Manual control ignored: mode HOLD" in rec.texts, 5.0, "the refusal in Hold")
            sticks[0] = 0.0
            await manual.start_position_control()
            assert v.mode.name == "POSCTL"
            start = rec.ned()
            sticks[:3] = [1.0, 0.0, 1.0]  # full forward, full climb
            await rec.wait(lambda: rec.ned()[0] > start[0] + 2.0, 5.0, "motion forward")
            pv = rec.pos[-1][1].velocity
            assert (pv.north_m_s, pv.east_m_s, pv.down_m_s) == pytest.approx((2.0, 0.0, -1.0), abs=0.02)  # MPC_XY_CRUISE, MPC_Z_VEL_MAX_UP
            sticks[:3] = [0.0, 0.0, 0.5]  # centred: hold
            await asyncio.sleep(0.3)
            here = rec.ned()
            await asyncio.sleep(0.3)
            assert math.dist(here, rec.ned()) < 0.01
        finally:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)


# ===================================================================== sans-IO ======
def make(autopilot: str = "px4", **kw: Any) -> VehicleHarness:
    v = MockVehicle(VehicleConfig(1, autopilot=autopilot, spawn=(0.0, 0.0, 0.0), **kw))
    h = VehicleHarness(v)
    h.run(1.0)
    return h


def acked(ack: Any) -> int:
    assert ack is not None, "no COMMAND_ACK"
    return int(ack.result)


def set_mode(h: VehicleHarness, name: str) -> None:
    mode = h.vehicle.modes.by_name[name]
    h.send(h.gcs.set_mode_encode(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode.custom_mode))
    assert h.vehicle.mode.name == name


def airborne_h(h: VehicleHarness, alt: float = 5.0) -> None:
    assert acked(h.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == 0
    if h.vehicle.px4:
        assert acked(h.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, DEFAULT_HOME.alt_m + alt)) == 0
    else:
        set_mode(h, "GUIDED")
        assert acked(h.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt)) == 0
    assert h.run_until(lambda: h.vehicle.position.down_m <= -alt + 1e-9, timeout_s=30, step_s=0.1)


def offboard(h: VehicleHarness) -> None:
    set_mode(h, "OFFBOARD" if h.vehicle.px4 else "GUIDED")


POS = 0b110111111000  # position only (velocity, acceleration, yaw rate ignored; yaw ignored)
POS_YAW = 0b100111111000
VEL = 0b110111000111  # velocity only
VEL_YAW_RATE = 0b010111000111
ACC = 0b110000111111  # acceleration only
ALL_IGNORED = 0b110111111111


def local(h: VehicleHarness, frame: int, mask: int, x: float = 0.0, y: float = 0.0, z: float = 0.0, vx: float = 0.0,
          vy: float = 0.0, vz: float = 0.0, ax: float = 0.0, ay: float = 0.0, az: float = 0.0, yaw: float = 0.0,
          yaw_rate: float = 0.0) -> list[Any]:
    return h.send(h.gcs.set_position_target_local_ned_encode(0, 1, 1, frame, mask, x, y, z, vx, vy, vz, ax, ay, az, yaw, yaw_rate))


def texts(msgs: list[Any]) -> list[str]:
    return [m.text for m in msgs if m.get_type() == "STATUSTEXT"]


def stream(h: VehicleHarness, send: Callable[[], Any], seconds: float, rate_hz: float = 10.0) -> None:
    """Send at ``rate_hz`` for ``seconds`` of sim time (the last message at the end)."""
    for _ in range(round(seconds * rate_hz)):
        h.run(1.0 / rate_hz)
        send()


def quaternion(roll: float, pitch: float, yaw: float) -> list[float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]


def turn_to(h: VehicleHarness, yaw: float) -> None:
    k = h.vehicle.kin
    local(h, M.MAV_FRAME_LOCAL_NED, POS_YAW, k.north, k.east, k.down, yaw=yaw)
    assert k.yaw == pytest.approx(yaw)


@pytest.mark.parametrize("frame", [M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED, M.MAV_FRAME_BODY_FRD])
def test_body_frame_velocity_is_rotated_by_the_heading(frame):
    h = make()
    airborne_h(h)
    offboard(h)
    turn_to(h, math.pi / 2)  # facing east
    k = h.vehicle.kin
    stream(h, lambda: local(h, frame, VEL, vx=1.0, vy=-0.5, vz=-0.2), 2.0)  # 1.9 s from the first to the last
    h.run(0.1)  # 0.1 s after the last setpoint: still flying it
    assert (k.vn, k.ve, k.vd) == pytest.approx((0.5, 1.0, -0.2))  # forward = east, left = north
    assert (k.north, k.east, k.down) == pytest.approx((0.5 * 2.0, 1.0 * 2.0, -5.0 - 0.2 * 2.0), abs=1e-6)  # float32 fields


def test_velocity_times_out_and_holds_px4_half_a_second():
    h = make()
    airborne_h(h)
    offboard(h)
    k = h.vehicle.kin
    assert h.vehicle.setpoint_timeout_s == 0.5
    stream(h, lambda: local(h, M.MAV_FRAME_LOCAL_NED, VEL, vx=2.0), 1.0)
    n_last = k.north
    got = h.run(2.0)
    assert k.north == pytest.approx(n_last + 2.0 * 0.5, abs=1e-12)  # flown for exactly the timeout, then held
    assert not k.velocity_control and (k.vn, k.ve, k.vd) == (0.0, 0.0, 0.0)
    assert texts(got) == ["Setpoint timeout: holding position"]
    assert h.vehicle.mode.name == "OFFBOARD"


def test_velocity_timeout_ardupilot_three_seconds_and_a_wall_floor_at_speedup():
    h = make("ardupilot")
    airborne_h(h)
    k = h.vehicle.kin
    assert h.vehicle.setpoint_timeout_s == 3.0 and h.vehicle.manual_timeout_s == 3.0  # GUID_TIMEOUT, RC_OVERRIDE_TIME
    local(h, M.MAV_FRAME_LOCAL_NED, VEL, vy=-1.0)
    e0 = k.east
    h.run(5.0)
    assert k.east == pytest.approx(e0 - 3.0, abs=1e-9)
    # clients stream in wall time: at a speed-up of 10, 0.5 s wall is 5 s sim
    assert MockVehicle(VehicleConfig(1, speedup=10.0)).setpoint_timeout_s == 5.0


def test_velocity_is_exact_for_any_time_step():
    ends = []
    for max_step in (math.inf, 0.37, 0.01):
        h = make()
        airborne_h(h)
        offboard(h)
        local(h, M.MAV_FRAME_LOCAL_NED, VEL, vx=1.3, vy=-0.7, vz=0.9)
        h.run(3.3, max_step_s=max_step)
        local(h, M.MAV_FRAME_LOCAL_NED, VEL_YAW_RATE, vx=-0.4, vy=0.2, vz=-1.1, yaw_rate=0.3)
        h.run(2.9, max_step_s=max_step)
        k = h.vehicle.kin
        ends.append((k.north, k.east, k.down, k.yaw))
    assert ends[1] == pytest.approx(ends[0], abs=1e-9) and ends[2] == pytest.approx(ends[0], abs=1e-9)
    n, e, d, yaw = ends[0]
    # a 0.5 s timeout cut each leg: 0.5 s at each velocity
    assert (n, e, d) == pytest.approx((0.5 * (1.3 - 0.4), 0.5 * (-0.7 + 0.2), -5.0 + 0.5 * (0.9 - 1.1)), abs=1e-6)
    assert yaw == pytest.approx(0.3 * 0.5)


def test_velocity_stops_at_the_ground_the_ceiling_and_the_range():
    h = make(max_altitude_m=8.0, max_range_m=12.0, max_speed_m_s=12.0)
    airborne_h(h, 2.0)
    offboard(h)
    k = h.vehicle.kin
    stream(h, lambda: local(h, M.MAV_FRAME_LOCAL_NED, VEL, vz=1.0), 3.0)  # down at 1 m/s from 2 m: the ground after 2 s
    assert k.down == 0.0 and k.vd == 0.0 and k.on_ground
    stream(h, lambda: local(h, M.MAV_FRAME_LOCAL_NED, VEL, vz=-5.0), 3.0)  # up at 5 m/s: the 8 m ceiling
    assert k.down == pytest.approx(-8.0) and k.vd == 0.0
    stream(h, lambda: local(h, M.MAV_FRAME_LOCAL_NED, VEL, vx=30.0, vy=30.0), 3.0)  # 30 m/s asked: 12 m/s flown
    assert math.hypot(k.north, k.east) == pytest.approx(12.0) and k.north == pytest.approx(k.east)
    assert not k.velocity_control or (k.vn, k.ve) == (0.0, 0.0)


def test_position_with_velocity_flies_to_the_position_and_mixed_axes():
    h = make()
    airborne_h(h)
    offboard(h)
    k = h.vehicle.kin
    local(h, M.MAV_FRAME_LOCAL_NED, 0b110000000000, 3.0, 4.0, -6.0, vx=9.0, vy=9.0, vz=9.0)  # velocity: feed-forward
    h.run(3.0)
    assert (k.north, k.east, k.down) == pytest.approx((3.0, 4.0, -6.0)) and not k.velocity_control
    # altitude by position, horizontal by velocity (a common pymavlink pattern)
    stream(h, lambda: local(h, M.MAV_FRAME_LOCAL_NED, 0b110111000011, z=-4.0, vx=1.0, vy=0.0, vz=3.0), 2.0)
    h.run(0.1)
    assert k.north == pytest.approx(3.0 + 2.0) and k.down == pytest.approx(-4.0)  # vz: feed-forward of z


def test_acceleration_is_integrated_into_the_velocity():
    h = make()
    airborne_h(h)
    offboard(h)
    k = h.vehicle.kin
    stream(h, lambda: local(h, M.MAV_FRAME_LOCAL_NED, ACC, ax=1.0, az=-0.5), 2.0)
    assert k.vel_ne == pytest.approx((1.9, 0.0))  # a x (time since the first setpoint of the stream)
    assert k.vel_d == pytest.approx(-0.95)
    assert (k.vn, k.ve) == pytest.approx((1.8, 0.0))  # flown so far: the velocity of the setpoint before
    assert k.north == pytest.approx(sum(0.1 * 0.1 * i for i in range(19)))  # piecewise constant, 0.1 s steps


def test_global_int_velocity_and_yaw_rate():
    h = make()
    airborne_h(h)
    offboard(h)
    k = h.vehicle.kin
    def send() -> Any:
        return h.send(h.gcs.set_position_target_global_int_encode(0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                                                  VEL_YAW_RATE, 0, 0, 0, -1.0, 0.5, 0.0, 0, 0, 0, 0, 0.2))
    stream(h, send, 1.0)
    assert (k.north, k.east) == pytest.approx((-0.9, 0.45)) and k.yaw == pytest.approx(0.18)


def test_yaw_is_relative_in_body_frames_and_absolute_in_local_frames():
    h = make()
    airborne_h(h)
    offboard(h)
    k = h.vehicle.kin
    turn_to(h, 1.0)
    local(h, M.MAV_FRAME_BODY_OFFSET_NED, POS_YAW, 0.0, 0.0, 0.0, yaw=0.5)
    assert k.yaw == pytest.approx(1.5)
    local(h, M.MAV_FRAME_LOCAL_OFFSET_NED, POS_YAW, 0.0, 0.0, 0.0, yaw=0.5)
    assert k.yaw == pytest.approx(0.5)


def test_attitude_target_tilt_is_velocity_and_thrust_is_climb():
    h = make()
    airborne_h(h)
    offboard(h)
    k = h.vehicle.kin
    q = quaternion(0.0, math.radians(-6.0), math.pi / 2)  # nose down 6 degrees, facing east
    ignore_rates = 0b111
    stream(h, lambda: h.send(h.gcs.set_attitude_target_encode(0, 1, 1, ignore_rates, q, 0, 0, 0, 0.75)), 1.0)
    assert (k.vn, k.ve, k.vd) == pytest.approx((0.0, 2.0, -0.5), abs=1e-6)  # 3 deg per m/s; (0.75 - 0.5) x 2 x climb rate
    assert k.yaw == pytest.approx(math.pi / 2)
    roll, pitch = k.attitude()
    assert (roll, pitch) == pytest.approx((0.0, math.radians(-6.0)))  # the reported attitude is the commanded one
    # thrust ignored: the altitude is held
    stream(h, lambda: h.send(h.gcs.set_attitude_target_encode(0, 1, 1, ignore_rates | 64, q, 0, 0, 0, 0.0)), 0.5)
    assert k.vd == 0.0
    # body rates: a roll rate tilts further to the right from the tilt now (2 m/s forward, east)
    rates_only = M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
    stream(h, lambda: h.send(h.gcs.set_attitude_target_encode(0, 1, 1, rates_only, [1, 0, 0, 0], math.radians(1.5), 0, 0, 0.5)), 2.0)
    assert k.vel_ne == pytest.approx((-1.5 * 1.9 / 3.0, 2.0), abs=1e-6)  # 1.9 s x 1.5 deg/s of roll = 0.95 m/s right (south)
    assert k.yaw == pytest.approx(math.pi / 2)
    # ... and the yaw rate turns
    stream(h, lambda: h.send(h.gcs.set_attitude_target_encode(0, 1, 1, rates_only | 0b011, [1, 0, 0, 0], 0, 0, -0.4, 0.5)), 2.0)
    assert k.yaw == pytest.approx(math.pi / 2 - 0.4 * 1.9, abs=1e-6)


def test_manual_control_in_px4_posctl_moves_and_times_out():
    h = make()
    airborne_h(h)
    v, k = h.vehicle, h.vehicle.kin
    sticks = h.gcs.manual_control_encode(1, 1000, 0, 1000, 0, 0)
    assert texts(h.send(sticks)) == ["Manual control ignored: mode HOLD"]
    assert texts(h.send(sticks)) == []  # once per sim second
    set_mode(h, "POSCTL")
    n0, d0 = k.north, k.down
    stream(h, lambda: h.send(sticks), 2.0)
    assert (k.vn, k.ve, k.vd) == pytest.approx((2.0, 0.0, -1.0))  # MPC_XY_CRUISE, MPC_Z_VEL_MAX_UP
    got = h.run(1.0)  # the sticks stop: 0.5 s later the vehicle holds
    assert k.north == pytest.approx(n0 + 2.0 * 2.4) and k.down == pytest.approx(d0 - 2.4)  # 1.9 s + 0.5 s
    assert texts(got) == ["Manual control lost: holding position"]
    # yaw stick and a right-left mix; centred sticks hold at once
    h.send(h.gcs.manual_control_encode(1, 0, -1000, 500, 1000, 0))
    h.run(0.2)
    assert k.yaw == pytest.approx(math.radians(150) * 0.2) and k.east < 0
    here = (k.north, k.east, k.down)
    h.send(h.gcs.manual_control_encode(1, 20, -20, 510, 0, 0))  # within the dead zone
    h.run(0.3)
    assert (k.north, k.east, k.down) == here
    assert v.manual_timeout_s == 0.5


def test_manual_control_in_ardupilot_loiter_and_alt_hold():
    h = make("ardupilot")
    airborne_h(h)
    k = h.vehicle.kin
    for mode in ("LOITER", "ALT_HOLD"):
        set_mode(h, mode)
        e0 = k.east
        h.send(h.gcs.manual_control_encode(1, 0, 1000, 0, 0, 0))  # right, throttle down
        h.run(1.0)
        assert (k.ve, k.vd) == pytest.approx((2.0, 1.0))  # WPNAV_SPEED, WPNAV_SPEED_DN
        assert k.east == pytest.approx(e0 + 2.0)
        h.send(h.gcs.manual_control_encode(1, 0, 0, 500, 0, 0))
    h.send(h.gcs.manual_control_encode(1, 0, 1000, 500, 0, 0))
    h.run(4.0)  # RC_OVERRIDE_TIME 3 s, then the vehicle holds
    assert not k.velocity_control
    other = h.gcs.manual_control_encode(7, 1000, 0, 500, 0, 0)  # for another system: not for this vehicle
    here = (k.north, k.east)
    h.send(other)
    h.run(0.5)
    assert (k.north, k.east) == here


def test_setpoints_not_flown_are_said_once_per_sim_second():
    h = make()
    airborne_h(h)
    k = h.vehicle.kin
    start = (k.north, k.east, k.down)
    got: list[Any] = []
    for _ in range(20):  # 20 Hz for 1 s in Hold
        got += local(h, M.MAV_FRAME_LOCAL_NED, VEL, vx=1.0)
        h.run(0.05)
    assert texts(got) == ["Setpoint held for OFFBOARD: mode HOLD"]
    assert (k.north, k.east, k.down) == start
    h.run(1.0)  # (the held velocity is stale now: Offboard does not fly it)
    offboard(h)
    refusals = [
        (lambda: local(h, M.MAV_FRAME_LOCAL_FRD, VEL, vx=1.0), "Setpoint refused: frame 20 not supported"),
        (lambda: local(h, M.MAV_FRAME_LOCAL_NED, ALL_IGNORED), "Setpoint refused: all fields ignored"),
        (lambda: local(h, M.MAV_FRAME_LOCAL_NED, VEL, vx=math.nan, vy=math.inf, vz=math.nan),
         "Setpoint refused: all fields ignored"),  # non-finite fields count as ignored
        (lambda: local(h, M.MAV_FRAME_LOCAL_NED, ACC | M.POSITION_TARGET_TYPEMASK_FORCE_SET, ax=1.0),
         "Setpoint refused: force setpoints not supported"),
        (lambda: h.send(h.gcs.set_position_target_global_int_encode(0, 1, 1, M.MAV_FRAME_LOCAL_NED, VEL, 0, 0, 0,
                                                                    1, 0, 0, 0, 0, 0, 0, 0)),
         "Setpoint refused: frame 1 not supported"),
        (lambda: h.send(h.gcs.set_attitude_target_encode(0, 1, 1, 0b111, [0, 0, 0, 0], 0, 0, 0, 0.5)),
         "Attitude refused: invalid quaternion"),
        (lambda: h.send(h.gcs.set_attitude_target_encode(0, 1, 1, 0b11000111, [1, 0, 0, 0], 0, 0, 0, 0.5)),
         "Attitude refused: all fields ignored"),
        (lambda: h.send(h.gcs.set_actuator_control_target_encode(0, 0, 1, 1, [0.5] * 8)), "Actuator control not supported"),
        (lambda: h.send(h.gcs.rc_channels_override_encode(1, 1, 1500, 1500, 1600, 1500, 0, 0, 0, 0)),
         "RC override not flown: use MANUAL_CONTROL"),
    ]
    for send, text in refusals:
        h.run(1.0)
        got = []
        for _ in range(10):
            got += send()
            h.run(0.05)
        assert texts(got) == [text], text
        assert (k.north, k.east, k.down) == start
    # the 50-character STATUSTEXT holds every refusal whole
    assert all(len(text) <= 50 for _, text in refusals)


def test_ardupilot_setpoints_outside_guided_are_ignored_and_said():
    h = make("ardupilot")
    airborne_h(h)
    set_mode(h, "LOITER")
    got = local(h, M.MAV_FRAME_LOCAL_NED, POS, 5.0, 5.0, -5.0)
    assert texts(got) == ["Setpoint ignored: mode LOITER, not GUIDED"]
    h.run(2.0)
    assert h.vehicle.kin.north == 0.0
    set_mode(h, "GUIDED")  # ArduPilot does not fly a setpoint sent before GUIDED
    h.run(2.0)
    assert h.vehicle.kin.north == 0.0


def test_px4_arming_in_offboard_flies_the_streamed_setpoint():
    h = make()
    offboard(h)
    k = h.vehicle.kin
    assert texts(local(h, M.MAV_FRAME_LOCAL_NED, POS, 0.0, 0.0, -3.0)) == ["Setpoint held until armed"]
    assert acked(h.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)) == 0
    h.run(3.5)
    assert k.down == pytest.approx(-3.0)
    # a velocity streamed in Hold is flown on switching to Offboard only while fresh
    set_mode(h, "HOLD")
    local(h, M.MAV_FRAME_LOCAL_NED, VEL, vx=1.0)
    h.run(1.0)
    offboard(h)
    h.run(1.0)
    assert k.north == 0.0 and not k.velocity_control
    set_mode(h, "HOLD")
    local(h, M.MAV_FRAME_LOCAL_NED, VEL, vx=1.0)
    h.run(0.2)
    offboard(h)
    h.run(1.0)
    assert k.north == pytest.approx(0.3)  # flown until 0.5 s after it was sent

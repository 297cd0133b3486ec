"""A :class:`~skymason.vehicles.base.Vehicle` over MAVLink with pymavlink (asyncio-native).

:class:`MavlinkVehicle` turns the pick-and-place actions into standard MAVLink command
sequences that PX4 and ArduPilot (and skymason's mock autopilot) understand:

- ``start``: wait for the heartbeat (refusing a duplicate system id), tell the flavour from
  it (PX4, ArduPilot; anything else is *generic*: a warning, no mode switches), request
  position telemetry, read HOME_POSITION, wait until the pre-arm checks pass (SYS_STATUS),
  then, as QGroundControl and MAVSDK do: on PX4 a best-effort *Hold* (PX4 takes off from any
  mode) and a bare NAV_TAKEOFF; on ArduPilot *GUIDED* (before arming, or after it where the
  autopilot wants that), arm, NAV_TAKEOFF. Refused commands are retried with back-off until
  ``ready_timeout_s``; the climb is done at the requested height or above (PX4's
  MIS_TAKEOFF_ALT), or where the vehicle stops climbing;
- ``fly_to``: DO_REPOSITION (COMMAND_INT, global frame) to the target converted from local
  NED around the site origin, re-sent every few seconds until the position telemetry
  (GLOBAL_POSITION_INT) is within ``arrival_tolerance_m``; arrival is never taken from the ACK;
- ``pick``: descend to ``grasp_height_m`` above the stock, DO_GRIPPER grab, climb back;
- ``place``: fly to the approach point above the slot, descend until the gripper point is at
  the brick's pose (``release_height_m`` above it, default 0), DO_GRIPPER release, climb back;
- ``observe_site``: ask the vehicle for the construction state (TUNNEL site protocol of
  :mod:`skymason.vehicles.site_protocol`) and decode it;
- ``land``: RETURN_TO_LAUNCH; ``land_here`` (a deconflicted mission's end, above home): NAV_LAND.

What a grab or a release did comes from the profile's grasp source
(:data:`~skymason.vehicles.flight_profile.GRASP_SOURCES`). With ``ack`` (the default, skymason's mock)
the gripper's COMMAND_ACK tells it: ACCEPTED = holding (grab) or placed (release); FAILED = not
holding (grab) or still holding (release); DENIED on a release = the brick fell (the slot was
filled, or no slot there): :attr:`Health.holding_brick` turns false and the mission fetches a
new brick. A real autopilot's ACK only says the actuator moved: use ``sensor`` (a grasp
sensor's NAMED_VALUE_INT ``GRASP``) or, knowingly, ``unconfirmed``. A vehicle silent for ``link_timeout_s`` raises
:class:`~skymason.vehicles.base.VehicleLost`; pymavlink errors never leave this module. All durations
are mission seconds of the link's clock (scaled like the autopilot's speed factor).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from typing import Any, TypedDict, Unpack

from pymavlink.dialects.v20 import common as mavlink2

from skymason.vehicles.geo import GeoOrigin, global_to_ned, ned_to_global
from skymason.vehicles.site_protocol import pad_payload
from skymason.planner.geometry import Ned
from skymason.vehicles.base import CommandRejected, Health, VehicleError, VehicleLost
from skymason.vehicles.flight_profile import FlightProfile, apply_profile
from skymason.vehicles.grasp import GRASP_SENSOR_NAME
from skymason.vehicles.mavlink_actions import MavlinkActions
from skymason.vehicles.site_source import SiteSource
from skymason.vehicles.mavlink_link import MavlinkLink, SystemState
from skymason.vehicles.startup import BootClockWatch, duplicate_id_message, flavour_of, wrong_id_message

__all__ = ["MavlinkVehicle", "PX4_HOLD", "ARDUPILOT_GUIDED", "flavour_of", "prearm_ok"]

logger = logging.getLogger(__name__)

M = mavlink2
PX4_HOLD = (4, 3)  # AUTO main mode, LOITER sub mode
ARDUPILOT_GUIDED = 4
_ACCEPTED = M.MAV_RESULT_ACCEPTED


_PREARM = M.MAV_SYS_STATUS_PREARM_CHECK


class _CommandOptions(TypedDict, total=False):
    """The keywords of :meth:`MavlinkLink.command` that :meth:`MavlinkVehicle._command` passes on."""

    component: int
    retries: int
    use_int: bool
    frame: int
    x: int
    y: int


class _RequireOptions(_CommandOptions, total=False):
    rounds: int


def prearm_ok(s: SystemState) -> bool:
    """Pre-arm checks pass, as SYS_STATUS reports them (PX4 and ArduPilot set the PREARM_CHECK
    sensor bit); a vehicle that does not report them counts as ready."""
    st = s.messages.get("SYS_STATUS")
    if st is None or not (st.onboard_control_sensors_present & _PREARM):
        return True
    return bool(st.onboard_control_sensors_health & _PREARM)


class MavlinkVehicle(MavlinkActions):
    """UAV ``uav_id`` (= MAVLink system id) behind ``link``.

    ``site_bricks`` is the structure's brick ids in order (slot order of the site protocol);
    ``origin`` the geodetic site origin (default: the vehicle's HOME_POSITION); heights,
    tolerances and timeouts come from ``profile`` (a :class:`~skymason.vehicles.flight_profile.FlightProfile`),
    any of whose fields can also be given as a keyword.
    """

    def __init__(
        self,
        link: MavlinkLink,
        uav_id: int,
        *,
        site_bricks: Sequence[int] = (),
        origin: GeoOrigin | None = None,
        profile: FlightProfile | None = None,
        site_source: SiteSource | None = None,
        **options: float,
    ) -> None:
        self.link = link
        self.clock = link.clock
        self.uav_id = uav_id
        self.origin = origin
        apply_profile(self, profile, options, link.clock.speedup)
        self._state: SystemState = link.system(uav_id)
        self._started = False
        self._connected = False
        self._ready_deadline_s = 0.0
        self._init_actions(site_bricks, site_source)
        self.flavour: str | None = None
        self.warnings: list[str] = []  # what start-up noticed and worked around

    # -- helpers ------------------------------------------------------------------------------
    def _silent(self) -> bool:
        return self.clock.now() - self._state.last_heard_s > self.link_timeout_s

    def _check_alive(self) -> None:
        if self._silent():
            raise VehicleLost(self.uav_id, f"no message for {self.link_timeout_s:g} s{self.link.refused_note(self.uav_id)}")
        hb = self._state.heartbeat
        if hb is not None:
            self._check_grounded(bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED), f"custom mode {hb.custom_mode}")

    async def _until(self, predicate: Callable[[SystemState], bool], timeout_s: float, what: str) -> None:
        """Wait for ``predicate`` on the telemetry; VehicleLost on silence, VehicleError on timeout."""
        deadline = self.clock.now() + timeout_s
        while True:
            # wait first, check silence after: datagrams queued while the loop was busy
            # elsewhere are read during the wait, so a stall of our own is not a lost vehicle
            left = deadline - self.clock.now()
            if await self.link.wait_for(self.uav_id, predicate, max(0.0, min(left, 0.5))):
                return
            self._check_alive()
            if deadline - self.clock.now() <= 0:
                raise VehicleError(self.uav_id, f"timed out after {timeout_s:g} s waiting for {what}")

    async def _command(self, command: int, params: tuple[float, ...] = (), *, rounds: int = 4,
                       **kw: Unpack[_CommandOptions]) -> int:
        """Send a command and return its MAV_RESULT. Lost ACKs are resent (5 resends a round);
        while telemetry still flows, up to ``rounds`` rounds: a lossy link is not a lost
        vehicle. ``confirmation`` counts up across the rounds, so every resend is one to the
        autopilot, which answers it from its last result instead of acting twice (a lost ACK
        is not a second release). Raises VehicleLost on silence, VehicleError if the ACK
        never comes."""
        r, start = 0, self.clock.now()
        # at least the link time-out's worth of rounds (wall-floored): a busy machine that
        # delays the ACKs makes a slower command, not a failed one
        while r < rounds or self.clock.now() - start < self.link_timeout_s:
            ack = await self.link.command(self.uav_id, command, params, timeout_s=self.ack_timeout_s,
                                          give_up=self._silent, first_confirmation=6 * r, **kw)
            if ack is not None:
                return int(ack.result)
            self._check_alive()
            r += 1
        raise VehicleError(self.uav_id, f"no COMMAND_ACK for command {command} although the vehicle is heard")

    async def _require(self, command: int, params: tuple[float, ...] = (), what: str = "",
                       **kw: Unpack[_RequireOptions]) -> None:
        r = await self._command(command, params, **kw)
        if r != _ACCEPTED:
            raise CommandRejected(self.uav_id, f"{what or command} rejected (MAV_RESULT {r})")

    def _ned_of(self, s: SystemState) -> Ned | None:
        g = s.messages.get("GLOBAL_POSITION_INT")
        if g is None or self.origin is None:
            return None
        n, e, d = global_to_ned(self.origin, g.lat / 1e7, g.lon / 1e7, g.alt / 1e3)
        return Ned(n, e, d)

    # -- the Vehicle interface ------------------------------------------------------------------
    async def start(self) -> None:
        """:meth:`connect`, then arm and take off (see :meth:`_take_off`)."""
        if self._started:
            return
        await self.connect()
        await self._arm_and_take_off(self._ready_deadline_s)
        self._started = True

    async def connect(self) -> None:
        """On the ground: the heartbeat, the home position (the site origin if none was
        given), position telemetry, the duplicate-id watch and the pre-arm checks; no arming."""
        if self._connected:
            return
        # the vehicle speaks first on udpin links; wait for its heartbeat
        if not await self.link.wait_for(self.uav_id, lambda s: s.heartbeat is not None, self.connect_timeout_s):
            wrong = wrong_id_message(self.uav_id, self.link.url, self.link.heard_ids())
            if wrong is not None:  # another vehicle answers there: a set-up error, not a silent vehicle
                raise VehicleError(self.uav_id, wrong)
            raise VehicleLost(self.uav_id, f"no heartbeat within {self.connect_timeout_s:g} s on {self.link.url}")
        self._refuse_duplicate()
        self.flavour = flavour_of(self._state.heartbeat.autopilot)
        if self.flavour == "generic":
            self.warnings.append(f"HEARTBEAT says MAV_AUTOPILOT {self._state.heartbeat.autopilot} (neither PX4 nor "
                                 "ArduPilot): no mode switches, a plain NAV_TAKEOFF")
            logger.warning("UAV %d: %s", self.uav_id, self.warnings[-1])
        for msg_id, hz in ((M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 10.0), (M.MAVLINK_MSG_ID_HOME_POSITION, 1.0)):
            try:  # best effort: autopilots stream position by default anyway
                await self._command(M.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, 1e6 / hz), rounds=1)
            except VehicleLost:
                raise
            except VehicleError:
                pass
        deadline = self.clock.now() + self.ready_timeout_s
        if self.origin is None:
            for attempt in range(10):  # a lossy link may eat the request or the answer: ask again
                try:
                    await self._command(M.MAV_CMD_REQUEST_MESSAGE, (M.MAVLINK_MSG_ID_HOME_POSITION,), rounds=1)
                    await self._until(lambda s: "HOME_POSITION" in s.messages, 3.0, "HOME_POSITION")
                    break
                except VehicleLost:
                    raise
                except VehicleError:
                    if attempt == 9:
                        raise
            h = self._state.messages["HOME_POSITION"]
            self.origin = GeoOrigin(h.latitude / 1e7, h.longitude / 1e7, h.altitude / 1e3)
        await self._until(lambda s: "GLOBAL_POSITION_INT" in s.messages, 10.0, "a position")
        await self._watch_for_duplicates()
        await self._until(prearm_ok, max(0.0, deadline - self.clock.now()), "the pre-arm checks to pass")
        self._ready_deadline_s = deadline
        self._connected = True

    async def _read_param(self, name: str) -> float | None:
        """One parameter's value (PARAM_REQUEST_READ), or ``None`` if it is not answered."""
        self.link.send(self.link.mav.param_request_read_encode(self.uav_id, 1, name.encode(), -1), self.uav_id)

        def got(s: SystemState) -> bool:
            m = s.messages.get("PARAM_VALUE")
            return m is not None and str(m.param_id).rstrip("\x00") == name

        try:
            await self._until(got, self.ack_timeout_s, f"parameter {name}")
        except VehicleLost:
            raise
        except VehicleError:
            return None
        return float(self._state.messages["PARAM_VALUE"].param_value)

    def _boot_clock(self) -> BootClockWatch:
        return self._state.boot_clock

    def _refuse_duplicate(self) -> None:
        """Two vehicles with this system id: by their addresses, or (behind one address, a
        router or a radio) by their boot clocks (:class:`~skymason.vehicles.startup.BootClockWatch`)."""
        dup = self._state.duplicate
        if dup is not None:
            (h1, p1), (h2, p2) = dup
            raise VehicleError(self.uav_id, duplicate_id_message(self.uav_id, f"{h1}:{p1} and {h2}:{p2}"))
        super()._refuse_duplicate()

    async def _accepted(self, command: int, params: tuple[float, ...], what: str) -> None:
        """One attempt of ``command``; CommandRejected unless ACCEPTED, naming the answer and
        the autopilot's last STATUSTEXT."""
        r = await self._command(command, params)
        if r != _ACCEPTED:
            said = f"; the autopilot said: {self._state.statustext[-1]!r}" if self._state.statustext else ""
            raise CommandRejected(self.uav_id, f"{what} rejected (MAV_RESULT {r}){said}")

    async def _set_mode(self, mode: str) -> None:
        custom = PX4_HOLD if mode == "hold" else (ARDUPILOT_GUIDED,)
        await self._accepted(M.MAV_CMD_DO_SET_MODE, (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, *custom),
                             f"set {'Hold' if mode == 'hold' else 'GUIDED'} mode")

    async def _arm(self) -> None:
        await self._accepted(M.MAV_CMD_COMPONENT_ARM_DISARM, (1,), "arm")

    async def _take_off(self) -> None:
        """NAV_TAKEOFF to ``flight_alt_m`` above the site origin, in the frame of param7 each
        autopilot reads. PX4 (and a generic autopilot): AMSL metres, ``origin.alt_m +
        flight_alt_m``. ArduPilot: metres above *home* (ArduCopter GCS_Mavlink.cpp passes
        ``param7 * 100`` to ``do_user_takeoff``; mode_guided.cpp ``do_user_takeoff_start`` sets
        it ``ABOVE_HOME``), so ``flight_alt_m + origin.alt_m - home altitude``
        (:meth:`_home_alt_m`): a vehicle switched on below or above the site origin still flies
        at the site frame's flight altitude."""
        assert self.origin is not None  # start() has the site origin before it takes off
        alt = self.origin.alt_m + self.flight_alt_m
        if self.flavour == "ardupilot":
            height = alt - await self._home_alt_m()
            if height < 0.5:
                raise VehicleError(self.uav_id, f"take-off: the flight altitude ({self.flight_alt_m:g} m above the site "
                                                f"origin) is {height:.1f} m above this vehicle's home: raise the profile's flight_alt_m, "
                                                "or check the site origin's altitude")
            params: tuple[float, ...] = (0, 0, 0, 0, 0, 0, height)
        else:
            params = (-1, 0, 0, math.nan, math.nan, math.nan, alt)
        await self._accepted(M.MAV_CMD_NAV_TAKEOFF, params, "take off")

    async def _home_alt_m(self) -> float:
        """The vehicle's home altitude, metres AMSL: its HOME_POSITION (asked for if none came
        yet), else its position's ``alt - relative_alt`` (GLOBAL_POSITION_INT.relative_alt is
        above home on ArduPilot: GCS_Common.cpp ``global_position_int_relative_alt``)."""
        if "HOME_POSITION" not in self._state.messages:
            try:
                await self._command(M.MAV_CMD_REQUEST_MESSAGE, (M.MAVLINK_MSG_ID_HOME_POSITION,), rounds=1)
                await self._until(lambda s: "HOME_POSITION" in s.messages, 3.0, "HOME_POSITION")
            except VehicleLost:
                raise
            except VehicleError:
                pass
        h = self._state.messages.get("HOME_POSITION")
        if h is not None:
            return float(h.altitude) / 1e3
        g = self._state.messages["GLOBAL_POSITION_INT"]  # (connect() waited for a position)
        return (float(g.alt) - float(g.relative_alt)) / 1e3

    # -- the MAVLink primitives of MavlinkActions --------------------------------------------------
    async def wait_until(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
        await self._until(lambda s: predicate(), timeout_s, what)

    def _ned(self) -> Ned | None:
        return self._ned_of(self._state)

    async def _send_goto(self, target: Ned, deadline_s: float) -> None:
        """DO_REPOSITION as COMMAND_INT in the global frame (lost ACKs are resent by ``_command``)."""
        assert self.origin is not None  # fly_to() flies only once the site origin is known
        g = ned_to_global(self.origin, target)
        r = await self._command(
            M.MAV_CMD_DO_REPOSITION, (-1, M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, math.nan, 0, 0, g.alt_m),
            use_int=True, frame=M.MAV_FRAME_GLOBAL, x=round(g.lat_deg * 1e7), y=round(g.lon_deg * 1e7),
        )
        if r != _ACCEPTED:
            raise CommandRejected(self.uav_id, f"reposition rejected (MAV_RESULT {r})")

    async def _gripper(self, action: int) -> int:
        return await self._command(M.MAV_CMD_DO_GRIPPER, (1, action))

    def _grasp_report(self) -> tuple[int, int, int] | None:
        v = self._state.named_ints.get(GRASP_SENSOR_NAME)
        return None if v is None else (v[0], v[1], self._state.ack_arrival.get(M.MAV_CMD_DO_GRIPPER, 0))

    async def send_tunnel(self, payload_type: int, payload: bytes) -> None:
        self.link.send(self.link.mav.tunnel_encode(self.uav_id, 1, payload_type, len(payload), pad_payload(payload)),
                       self.uav_id)

    def take_tunnel(self) -> list[Any]:
        got = list(self._state.tunnel)
        self._state.tunnel.clear()
        return got

    async def check_alive(self) -> None:
        if self._started:
            self._check_alive()

    async def health(self) -> Health:
        now = self.clock.now()
        s = self._state
        alive = now - s.last_heard_s <= self.link_timeout_s
        hb = s.heartbeat
        armed = bool(hb and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        bat = s.messages.get("BATTERY_STATUS")
        pct = None if bat is None or bat.battery_remaining < 0 else float(bat.battery_remaining)
        return Health(self.uav_id, alive, armed, self._ned_of(s), s.last_heard_s, pct, self._holding)

    async def land(self) -> None:
        self._landing = True  # disarmed from now on is landed, not grounded by a failsafe
        try:
            await self._command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        except VehicleError:
            pass

    async def land_here(self) -> None:
        """NAV_LAND where the vehicle is (no return climb)."""
        self._landing = True
        try:
            await self._command(M.MAV_CMD_NAV_LAND)
        except VehicleError:
            pass

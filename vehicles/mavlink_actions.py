"""The pick-and-place over MAVLink, written once for both adapters.

:class:`MavlinkActions` holds what the pymavlink adapter (:mod:`skymason.vehicles.mavlink`) and the
MAVSDK adapter (:mod:`skymason.vehicles.mavsdk_vehicle`) do alike once the vehicle is in the air:

- ``fly_to``: send a goto (DO_REPOSITION) and re-send it every ``resend_s`` until the
  *position telemetry* is within the tolerances of the target (transit: ``arrival_tolerance_m``
  / ``vertical_tolerance_m``; grasp and release points: the ``precise_`` ones), within a
  budget of 30 s plus three times the flight time at ``expected_speed_m_s``. Arrival is never
  taken from a command acknowledgement;
- ``pick``: down to the grasp point (``gripper_offset_m`` above the gripper point, refused
  below ``min_clearance_m``), DO_GRIPPER grab, climb back to where it started (the point it
  was last sent to and is within the arrival tolerances of, not a tolerance short of that);
- ``place``: the approach point above the slot (precise: settled there before the way down),
  down until the gripper point is at the brick's pose, DO_GRIPPER release, climb back to the
  approach point;
- what a grab or a release did, by the profile's grasp source (:mod:`skymason.vehicles.grasp`): the
  ACK, a grasp sensor's NAMED_VALUE_INT ``GRASP`` that arrived after the ACK, or nothing;
- the site observation through ``site_source`` (by default the TUNNEL site protocol,
  :class:`~skymason.vehicles.site_source.TunnelSiteSource`, over the adapter's link);
- the end of start-up, per flavour, as QGroundControl and MAVSDK do it
  (:meth:`_arm_and_take_off`): on PX4 a best-effort *Hold* (PX4 takes off from any mode); on
  ArduPilot *GUIDED* before arming, or after it where the autopilot wants that; arm; take
  off; every refusal retried with back-off until the readiness deadline
  (:func:`~skymason.vehicles.startup.retry_refused`); the climb done at the requested height or above
  (:func:`~skymason.vehicles.startup.wait_for_climb`).

An adapter provides the MAVLink primitives: :meth:`_send_goto`, :meth:`wait_until`,
:meth:`_ned`, :meth:`_gripper`, :meth:`_grasp_report`, :meth:`send_tunnel`,
:meth:`take_tunnel`, :meth:`_read_param`, :meth:`_check_alive`, and one attempt each of
:meth:`_set_mode`, :meth:`_arm`, :meth:`_take_off`. Positions are local NED metres around the site origin ``origin``; times
mission seconds of the adapter's clock.
"""

from __future__ import annotations

import abc
import logging
import math
from collections.abc import Awaitable, Callable, Sequence
from typing import Any

from skymason.planner.durations import slot_approach
from skymason.planner.geometry import Ned
from skymason.planner.structure import Brick
from skymason.vehicles.base import Vehicle, VehicleError, VehicleLost
from skymason.vehicles.clock import Clock
from skymason.vehicles.errors import VehicleGrounded, grounded_message
from skymason.vehicles.flight_profile import FlightProfile, grasp_point
from skymason.vehicles.geo import GeoOrigin
from skymason.vehicles.grasp import (GRASP_ACK_PARAM, GRASP_SENSOR_NAME, ack_blind_warning, confirmation_of, grasp_outcome,
                                     no_sensor_report)
from skymason.vehicles.site_source import SiteSource, TunnelSiteSource
from skymason.vehicles.startup import BootClockWatch, duplicate_id_message, retry_refused, wait_for_climb

__all__ = ["MavlinkActions", "GRIPPER_ACTION_GRAB", "GRIPPER_ACTION_RELEASE", "flight_budget_s"]

GRIPPER_ACTION_RELEASE = 0
GRIPPER_ACTION_GRAB = 1

logger = logging.getLogger(__name__)


SETTLE_DWELL_S = 0.5
"""How long a vehicle must stay over a slot's approach point before it goes down, mission seconds."""
SETTLE_TRIES = 4
"""Precise gotos to the approach point before the way down starts anyway."""

GRASP_ACK_TRIES = 3
"""Times the grasp-ACK parameter is asked for before an autopilot is taken not to have it."""


def flight_budget_s(distance_m: float, speed_m_s: float) -> float:
    """How long a flight of ``distance_m`` may take before it is an error: 30 s plus three
    times the flight time at ``speed_m_s``.

    >>> flight_budget_s(20.0, 2.0)
    60.0
    """
    return 30.0 + 3.0 * distance_m / speed_m_s


class MavlinkActions(Vehicle):
    """The flight and gripper sequences of a MAVLink vehicle (see the module docstring).

    Subclasses set ``clock``, ``uav_id``, ``origin`` and the :class:`~skymason.vehicles.flight_profile.FlightProfile`
    fields (``apply_profile``), call :meth:`_init_actions`, and implement the primitives."""

    clock: Clock
    origin: GeoOrigin | None
    flavour: str | None
    warnings: list[str]
    _holding: bool
    _started: bool  # took off (start() done)

    # the FlightProfile fields, set by apply_profile
    profile: FlightProfile
    flight_alt_m: float
    arrival_tolerance_m: float
    vertical_tolerance_m: float
    precise_tolerance_m: float
    precise_vertical_tolerance_m: float
    gripper_offset_m: float
    min_clearance_m: float
    grasp_height_m: float
    release_height_m: float
    approach_m: float
    link_timeout_s: float
    ack_timeout_s: float
    resend_s: float
    expected_speed_m_s: float
    connect_timeout_s: float
    ready_timeout_s: float
    grasp: str
    grasp_timeout_s: float

    def _init_actions(self, site_bricks: Sequence[int], site_source: SiteSource | None) -> None:
        self.vehicle_speed_m_s: float | None = None  # the autopilot's cruise speed, where it says
        self.site_bricks = tuple(site_bricks)
        self._holding = False
        self._reached: Ned | None = None  # the target of the last fly_to that arrived
        self.ack_reports_grasp: bool | None = None  # the autopilot's DO_GRIPPER ACK reports grasps (learn_grasp_contract)
        self._jaws_open: bool | None = None  # the gripper was last opened (True), closed (False), or not known
        self.may_be_airborne = False
        self.site_source = site_source if site_source is not None else TunnelSiteSource(self, self.site_bricks)
        self.grasp_sensor: Any = None  # a grasp sensor elsewhere (a site process's, vehicles/site_link.py); None: the vehicle's own
        self._landing = False  # land()/land_here() asked: a disarm is the landing's end (else VehicleGrounded)
        self._armed_in_flight = False  # the autopilot said armed since take-off

    # -- primitives of an adapter ---------------------------------------------------------------
    @abc.abstractmethod
    def _ned(self) -> Ned | None:
        """The latest position telemetry in local NED metres around ``origin`` (None: none yet)."""

    @abc.abstractmethod
    async def _send_goto(self, target: Ned, deadline_s: float) -> None:
        """Send one goto (DO_REPOSITION) to ``target``. CommandRejected if it is refused; a lost
        answer on a link that still carries telemetry is not an error before ``deadline_s``."""

    @abc.abstractmethod
    async def wait_until(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Wait for ``predicate`` on the telemetry; VehicleLost on silence, VehicleError on time-out."""

    @abc.abstractmethod
    async def _gripper(self, action: int) -> int:
        """One DO_GRIPPER (``GRIPPER_ACTION_GRAB`` / ``_RELEASE``); its ACK's MAV_RESULT."""

    @abc.abstractmethod
    def _grasp_report(self) -> tuple[int, int, int] | None:
        """The grasp sensor: ``(value, arrival no. of the report, arrival no. of the last
        DO_GRIPPER ACK)``, arrival numbers counting the adapter's received ACKs and reports in
        order; None if no report came yet."""

    @abc.abstractmethod
    async def send_tunnel(self, payload_type: int, payload: bytes) -> None:
        """Send a TUNNEL message to the vehicle (the site protocol)."""

    @abc.abstractmethod
    def take_tunnel(self) -> list[Any]:
        """TUNNEL messages received from the vehicle since the last call."""

    @abc.abstractmethod
    async def _read_param(self, name: str) -> float | None:
        """One parameter's value, or None if the vehicle does not answer (VehicleLost on silence)."""

    async def _read_cruise_speed(self) -> None:
        """Respect the vehicle's own cruise speed (PX4 MPC_XY_CRUISE, ArduPilot WPNAV_SPEED in
        cm/s) in the flight-time budgets: a slower vehicle gets longer ones. Best effort."""
        name, scale = ("WPNAV_SPEED", 0.01) if getattr(self, "flavour", None) == "ardupilot" else ("MPC_XY_CRUISE", 1.0)
        v = await self._read_param(name)
        if v is not None and math.isfinite(v) and v * scale > 0.05:
            self.vehicle_speed_m_s = v * scale
            self.expected_speed_m_s = min(self.expected_speed_m_s, v * scale)

    @abc.abstractmethod
    def _check_alive(self) -> None:
        """Raise VehicleLost if the vehicle has been silent for ``link_timeout_s``."""

    def _check_grounded(self, armed: bool, mode: str | None = None) -> None:
        """After take-off and before a landing asked for: raise VehicleGrounded once the
        vehicle, seen armed in flight (``armed``: what the autopilot says now), reports itself
        disarmed (a failsafe brought it down). Only the change counts: an autopilot that never
        reports armed (MAVSDK's server plugins) is not grounded."""
        if not self._started or self._landing:
            return
        if armed:
            self._armed_in_flight = True
        elif self._armed_in_flight:
            raise VehicleGrounded(self.uav_id, grounded_message(mode))

    @abc.abstractmethod
    async def _set_mode(self, mode: str) -> None:
        """One attempt to switch to ``"hold"`` (PX4) or ``"guided"`` (ArduPilot); CommandRejected if refused."""

    @abc.abstractmethod
    async def _arm(self) -> None:
        """One arming attempt; CommandRejected if refused."""

    @abc.abstractmethod
    async def _take_off(self) -> None:
        """One take-off command to ``flight_alt_m`` above the site origin; CommandRejected if refused."""

    @abc.abstractmethod
    def _boot_clock(self) -> BootClockWatch:
        """The watch of this system id's position telemetry boot clocks (two senders?)."""

    def _refuse_duplicate(self) -> None:
        """Two autopilots answer as this system id: refused, with the one message of
        :func:`~skymason.vehicles.startup.duplicate_id_message` (adapters that see addresses add that)."""
        if self._boot_clock().duplicate:
            raise VehicleError(self.uav_id, duplicate_id_message(self.uav_id, "their position telemetry carries two boot clocks"))

    async def _watch_for_duplicates(self) -> None:
        """Look at a second of position telemetry (10 samples, at most 3 s) for two senders
        (:class:`~skymason.vehicles.startup.BootClockWatch`), then :meth:`_refuse_duplicate`."""
        watch = self._boot_clock()
        try:
            await self.wait_until(lambda: watch.samples >= 10 or watch.duplicate, 3.0, "position telemetry")
        except VehicleLost:
            raise
        except VehicleError:
            pass  # a slow stream: judge on what came
        self._refuse_duplicate()

    def _refusal_is_final(self, exc: VehicleError) -> bool:
        """A refusal no retry will change (UNSUPPORTED)."""
        return "UNSUPPORTED" in str(exc) or "(MAV_RESULT 3)" in str(exc)

    async def _arm_and_take_off(self, deadline_s: float) -> None:
        """Modes, arming, take-off and climb for the vehicle's flavour (module docstring);
        refusals retried until mission time ``deadline_s``."""
        def retry(once: Callable[[], Awaitable[None]]) -> Awaitable[None]:
            return retry_refused(self.clock, once, deadline_s=deadline_s, check_alive=self._check_alive,
                                 final=self._refusal_is_final)

        in_guided = False
        try:
            if self.flavour == "px4":  # PX4 takes off from any mode: Hold is a nicety
                await self._set_mode("hold")
            elif self.flavour == "ardupilot":  # GUIDED before arming, if the autopilot takes it then
                await self._set_mode("guided")
                in_guided = True
        except VehicleLost:
            raise
        except VehicleError as exc:
            if self.flavour == "px4":
                self.warnings.append(f"{exc}; taking off without it")
        await self._read_cruise_speed()
        await self.learn_grasp_contract()
        self.may_be_airborne = True  # from the first arm command on, it may leave the ground
        await retry(self._arm)
        if self.flavour == "ardupilot" and not in_guided:  # it takes off in GUIDED only; some allow it armed only
            await retry(lambda: self._set_mode("guided"))
        await retry(self._take_off)

        def height() -> float | None:
            p = self._ned()
            return None if p is None else -p.down_m

        await wait_for_climb(self.clock, height, target_m=self.flight_alt_m,
                             tolerance_m=max(self.vertical_tolerance_m, 0.1), timeout_s=60.0 + self.flight_alt_m * 5,
                             uav_id=self.uav_id, check_alive=self._check_alive)

    def _ready(self) -> bool:
        return self.origin is not None

    @property
    def position(self) -> Ned:
        """The latest position telemetry (local NED metres; the site origin before any came:
        see :attr:`position_known`)."""
        p = self._ned()
        return p if p is not None else Ned(0.0, 0.0, 0.0)

    @property
    def position_known(self) -> bool:
        """Whether any position telemetry came (else :attr:`position` is only a placeholder)."""
        return self._ned() is not None

    # -- flight -------------------------------------------------------------------------------
    async def fly_to(self, target: Ned, *, precise: bool = False) -> None:
        """Fly to ``target`` (local NED metres); ``precise`` (a grasp or release point) uses the
        tighter tolerances. VehicleError if it is not there within :func:`flight_budget_s`."""
        if not self._ready():
            raise VehicleError(self.uav_id, "not started (no site origin yet)")
        tol, vtol = ((self.precise_tolerance_m, self.precise_vertical_tolerance_m) if precise
                     else (self.arrival_tolerance_m, self.vertical_tolerance_m))

        def arrived() -> bool:
            p = self._ned()
            return p is not None and p.horizontal_distance_to(target) <= tol and abs(p.down_m - target.down_m) <= vtol

        budget = flight_budget_s(self.position.distance_to(target), self.expected_speed_m_s)
        deadline = self.clock.now() + budget
        while True:
            await self._send_goto(target, deadline)
            try:
                await self.wait_until(arrived, min(self.resend_s, max(0.1, deadline - self.clock.now())), "arrival")
                self._reached = target
                return
            except VehicleLost:
                raise
            except VehicleError:
                if self.clock.now() >= deadline:
                    raise VehicleError(self.uav_id, f"did not reach {target} within {budget:.0f} s") from None

    async def _climb(self, target: Ned) -> None:
        """Climb back after a grab or release. Its outcome is already known: a link trouble
        now must not hide it, so it surfaces at the next action instead."""
        try:
            await self.fly_to(target)
        except VehicleError:
            pass

    # -- gripper ------------------------------------------------------------------------------
    async def learn_grasp_contract(self) -> bool:
        """Whether the autopilot's DO_GRIPPER ACK reports grasps: it answers the parameter
        :data:`~skymason.vehicles.grasp.GRASP_ACK_PARAM` with 1 (skymason's mock); any other
        answer, or none (PX4, ArduPilot), is no. Asked once, on the ground (idempotent); with
        ``--grasp ack`` a no is warned about loudly (logged, and in :attr:`warnings`) and every
        placement counts as unconfirmed (:attr:`confirmed_by`). Asked up to
        :data:`GRASP_ACK_TRIES` times: on a lossy link the request or its answer may be lost,
        and a lost answer must not make the mock's grasp-reporting ACK look blind."""
        if self.ack_reports_grasp is not None:
            return self.ack_reports_grasp
        v = None
        for _ in range(GRASP_ACK_TRIES):
            v = await self._read_param(GRASP_ACK_PARAM)
            if v is not None:
                break
        self.ack_reports_grasp = v is not None and math.isfinite(v) and v >= 0.5
        if self.grasp == "ack" and not self.ack_reports_grasp:
            self.warnings.append(ack_blind_warning(self.uav_id))
            logger.warning("%s", self.warnings[-1])
        return self.ack_reports_grasp

    @property
    def confirmed_by(self) -> str:
        """What confirms a release reported placed (:func:`~skymason.vehicles.grasp.confirmation_of`):
        ``sensor``, ``grasp_ack`` (an autopilot whose ACK reports grasps) or ``ack_only``."""
        return confirmation_of(self.grasp, self.ack_reports_grasp)

    async def _open_if_closed(self) -> None:
        """Before a grab on an autopilot whose ACK does not report grasps: open the gripper
        unless it is known open. PX4 closes it at boot, and answers a grab of a closed gripper
        ACCEPTED without moving it (payload_deliverer.cpp: "already satisfied"), so a grab that
        closed on nothing, or the first one, would never close on a brick."""
        if self._jaws_open or self.ack_reports_grasp:
            return
        await self._gripper(GRIPPER_ACTION_RELEASE)
        self._jaws_open = True

    async def _grasp(self, action: int) -> bool:
        """One DO_GRIPPER and what it did, by the grasp source (:func:`~skymason.vehicles.grasp.grasp_outcome`):
        for a grab, whether a brick is now held; for a release, whether it left the gripper onto
        the slot. Updates ``holding_brick``."""
        if self.grasp == "sensor" and self.grasp_sensor is not None:
            return await self._grasp_at_site(action)
        r = await self._gripper(action)
        self._jaws_open = action == GRIPPER_ACTION_RELEASE
        held = await self._grasp_sensor() if self.grasp == "sensor" else None
        ok, self._holding = grasp_outcome(self.grasp, action, r, self._holding, held)
        return ok

    async def _grasp_at_site(self, action: int) -> bool:
        """:meth:`_grasp` with a grasp sensor elsewhere (``grasp_sensor``, a site process's):
        its first report that arrived after the command was sent and shows the gripper in the
        commanded state (the site saw the servo move and decided what it did)."""
        sensor = self.grasp_sensor
        mark = sensor.mark()
        r = await self._gripper(action)
        self._jaws_open = action == GRIPPER_ACTION_RELEASE
        got = await sensor.wait(self.grasp_timeout_s, after=mark, closed=action == GRIPPER_ACTION_GRAB)
        if got is None:
            self._check_alive()
            raise VehicleError(self.uav_id, f"no report from the {sensor.name} within {self.grasp_timeout_s:g} s of the "
                                            "gripper command: is the site process watching this vehicle (its "
                                            "GLOBAL_POSITION_INT and SERVO_OUTPUT_RAW)?")
        ok, self._holding = grasp_outcome(self.grasp, action, r, self._holding, got[0])
        return ok

    async def _grasp_sensor(self) -> bool:
        """The grasp sensor's first report that arrived after the gripper command's ACK (a
        periodic report sent before the gripper moved is stale): True if a brick is held."""
        def fresh() -> bool:
            g = self._grasp_report()
            return g is not None and g[1] > g[2]

        try:
            await self.wait_until(fresh, self.grasp_timeout_s, f"the {GRASP_SENSOR_NAME} sensor")
        except VehicleLost:
            raise
        except VehicleError:
            raise no_sensor_report(self.uav_id, self.grasp_timeout_s) from None
        report = self._grasp_report()
        assert report is not None
        return report[0] == 1

    async def check_grasp_sensor(self) -> None:
        """On the ground, before arming, with the ``sensor`` grasp source: the grasp sensor
        answers. A periodic report heard within ``grasp_timeout_s`` will do; else the empty
        gripper is opened (a release on the ground holds no brick) and the report that must
        follow its ACK is waited for. :class:`VehicleError` if none comes: a sensor found
        missing only above the stock leaves the UAV there with nothing to go on. Other grasp
        sources: nothing to check."""
        if self.grasp != "sensor":
            return
        if self.grasp_sensor is not None:
            await self._check_site_grasp_sensor()
            return
        if self._grasp_report() is not None:
            return
        try:
            await self.wait_until(lambda: self._grasp_report() is not None, self.grasp_timeout_s,
                                  f"the {GRASP_SENSOR_NAME} sensor")
            return
        except VehicleLost:
            raise
        except VehicleError:
            pass
        await self._gripper(GRIPPER_ACTION_RELEASE)
        self._jaws_open = True
        await self._grasp_sensor()

    async def _check_site_grasp_sensor(self) -> None:
        """:meth:`check_grasp_sensor` with the site's grasp sensor: a report of this UAV within
        ``grasp_timeout_s``, else the gripper opened on the ground and the site's report that
        it is open waited for."""
        sensor = self.grasp_sensor
        if await sensor.wait(self.grasp_timeout_s) is not None:
            return
        mark = sensor.mark()
        await self._gripper(GRIPPER_ACTION_RELEASE)
        self._jaws_open = True
        if await sensor.wait(self.grasp_timeout_s, after=mark, closed=False) is None:
            raise VehicleError(self.uav_id, f"no report of UAV {self.uav_id} from the {sensor.name} within "
                                            f"{self.grasp_timeout_s:g} s, even after opening its gripper: is the site "
                                            "process watching this vehicle (its GLOBAL_POSITION_INT and SERVO_OUTPUT_RAW)?")

    def _here_nominally(self) -> Ned:
        """Where the vehicle is meant to be: the last target it reached, if it is still within
        the arrival tolerances of it (a climb back there ends where the caller sent it, not up
        to a tolerance short of a point that was itself a tolerance short), else its position."""
        p, goal = self.position, self._reached
        if goal is not None and p.horizontal_distance_to(goal) <= self.arrival_tolerance_m + 1e-9 \
                and abs(p.down_m - goal.down_m) <= self.vertical_tolerance_m + 1e-9:
            return goal
        return p

    async def _settle_over(self, point: Ned) -> None:
        """At ``point`` within the precise tolerances and still there, moved less than a quarter
        of the precise tolerance, :data:`SETTLE_DWELL_S` later (a few tries): settled over a
        slot before the way down. A vehicle counted arrived at the approach point while still
        braking from a long leg drifts on past the slot on its way down, and near the ground a
        land detector holds it there (ArduCopter SITL: 0.26 m off, against a 0.2 m tolerance,
        for good)."""
        for _ in range(SETTLE_TRIES):
            await self.fly_to(point, precise=True)
            before = self.position
            await self.clock.sleep(SETTLE_DWELL_S)
            p = self.position
            if p.horizontal_distance_to(point) <= self.precise_tolerance_m \
                    and p.horizontal_distance_to(before) <= self.precise_tolerance_m / 4 \
                    and abs(p.down_m - point.down_m) <= max(self.precise_vertical_tolerance_m, 0.1):
                return

    async def pick(self, brick: Brick, stock: Ned) -> bool:
        start = self._here_nominally()
        await self._open_if_closed()
        await self.fly_to(grasp_point(self, stock.above(self.grasp_height_m), stock.down_m, self.uav_id), precise=True)
        ok = await self._grasp(GRIPPER_ACTION_GRAB)
        await self._climb(start)
        return ok

    async def place(self, brick: Brick) -> bool:
        approach = slot_approach(brick, self.approach_m)
        if self.grasp_sensor is not None and self._jaws_open:
            # a site sees a release only when the servo opens: a brick still held after a
            # failed release is closed on again before it is released once more
            await self._gripper(GRIPPER_ACTION_GRAB)
            self._jaws_open = False
        await self._settle_over(approach)
        await self.fly_to(brick.pose.position.above(self.release_height_m + self.gripper_offset_m), precise=True)
        ok = await self._grasp(GRIPPER_ACTION_RELEASE)
        await self._climb(approach)
        return ok

    async def drop(self) -> None:
        await self._gripper(GRIPPER_ACTION_RELEASE)
        self._jaws_open = True
        self._holding = False

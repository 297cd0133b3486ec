"""A :class:`~skymason.vehicles.base.Vehicle` over MAVSDK 4 (the native ``libcmavsdk`` binding).

:class:`MavsdkVehicle` flies the very same action sequences as the pymavlink adapter
(:class:`skymason.vehicles.mavlink.MavlinkVehicle`), through MAVSDK plugins:

- ``start``: find the system by id on its connection, subscribe to position / home / armed /
  battery telemetry, set the position (10 Hz) and home (1 Hz) rates, take the site origin
  from the home position (unless given), switch to the flavour's position-hold mode (PX4
  *Hold* through ``Action.hold``, ArduPilot *GUIDED* through a raw DO_SET_MODE), arm, set the
  take-off altitude and take off to the UAV's flight altitude;
- ``fly_to``: ``Action.goto_location`` (DO_REPOSITION) to the target converted from local NED
  around the site origin, re-sent every ``resend_s`` until the *position telemetry* is within
  ``arrival_tolerance_m`` horizontally and ``vertical_tolerance_m`` vertically (never from the
  command result);
- ``pick``: descend to ``grasp_height_m`` above the stock, gripper grab, climb back;
- ``place``: fly to the approach point above the slot, descend until the gripper point is at
  the brick's pose (``release_height_m`` above it, default 0), gripper release, climb back;
- ``observe_site``: ask for the construction state with the TUNNEL site protocol of
  :mod:`skymason.vehicles.site_protocol`, sent and received with the ``MavlinkDirect`` plugin;
- ``land``: ``Action.return_to_launch``; ``land_here`` (a deconflicted mission's end, above home): ``Action.land``.

The gripper: MAVSDK's ``Gripper`` plugin folds MAV_RESULT_FAILED and MAV_RESULT_DENIED into
one ``GripperResult.FAILED``, so it cannot tell "the brick is still held" (FAILED on a
release) from "the brick fell" (DENIED). DO_GRIPPER is therefore a raw COMMAND_LONG sent with
``MavlinkDirect.send_message``, and its COMMAND_ACK is read from a ``MavlinkDirect``
subscription; :func:`gripper_outcome` maps its MAV_RESULT exactly like the pymavlink adapter
(ACCEPTED = held / placed, FAILED = not held / still held, DENIED on a release = the brick
fell and ``holding_brick`` turns false). ``MavlinkDirect.send_command`` would return the ACK
too, but it retransmits with ``confirmation`` 0: after a lost ACK the autopilot executes the
release a second time (DENIED, nothing held), and a placed brick is reported fallen. The
adapter resends itself with ``confirmation`` counted up (which autopilots answer from their
cache), as the pymavlink adapter. ``gripper="plugin"`` uses the Gripper plugin instead (a
DENIED release then looks like a failed one, see :func:`gripper_result_to_mav_result`).

Threads and time. Every MAVSDK call runs on a small thread pool owned by the connection,
never on the event loop: some "``_async``" entry points of the binding block their caller
(``Action.set_takeoff_altitude_async`` on PX4 waits for the whole parameter transfer), which on
the loop would also freeze an in-process mock autopilot. Telemetry callbacks arrive on
MAVSDK's callback thread and are handed to the loop with ``call_soon_threadsafe``, stamped with
the mission :class:`~skymason.vehicles.clock.Clock` there. All of this module's timeouts are mission
seconds; MAVSDK's own (command retransmission, 0.5 s by default) are wall seconds, so the
connection sets them with ``mavsdk_set_timeout_s`` (exported by ``libcmavsdk`` but not
wrapped in Python) to ``ack_timeout_s / speedup`` clamped to 0.05..0.5 s. MAVSDK's heartbeat
timeout (3 s wall) is not configurable and is not used: a vehicle silent for
``link_timeout_s`` mission seconds raises :class:`~skymason.vehicles.base.VehicleLost` from whatever
action it is in. MAVSDK exceptions never leave this module.

MAVLink 2 signing: not available. MAVSDK 4's Python binding (``libcmavsdk`` and its ctypes
wrapper) exposes no signing call (no key, no ``setup_signing``; its C API exports
configuration, connections, raw bytes and plugins only), so this backend refuses a signing key
with :data:`SIGNING_UNSUPPORTED`; fly signed with the pymavlink backend (``--backend mavlink``).

Several vehicles: one :class:`MavsdkConnection` (one ``Mavsdk`` instance, its C++ threads and
the thread pool) per connection URL; vehicles sharing a URL (a shared MAVLink bus) share it
and are told apart by system id. :func:`connect_mavsdk_fleet` builds the vehicles of a fleet.
:meth:`MavsdkVehicle.close` releases the subscriptions, the pool and (with its last user) the
``Mavsdk`` instance, so nothing is left running at interpreter exit.
"""


from __future__ import annotations

import asyncio
import json
import math
import types
from collections.abc import Callable, Sequence
from typing import Any

from skymason.vehicles.geo import GeoOrigin
from skymason.planner.geometry import Ned
from skymason.vehicles.base import CommandRejected, Health, VehicleError, VehicleLost
from skymason.vehicles.flight_profile import FlightProfile, apply_profile
from skymason.vehicles.clock import Clock
from skymason.vehicles.grasp import GRASP_SENSOR_NAME
from skymason.vehicles.mavlink_actions import GRIPPER_ACTION_GRAB, MavlinkActions
from skymason.vehicles.site_source import SiteSource
from skymason.vehicles.startup import BootClockWatch, flavour_of, wrong_id_message
from skymason.vehicles.mavsdk_connection import (
    log, SIGNING_UNSUPPORTED, MAV_RESULT_ACCEPTED, MAV_RESULT_IN_PROGRESS, MAV_RESULT_TEMPORARILY_REJECTED, MAV_CMD_DO_SET_MODE, MAV_CMD_DO_GRIPPER, MAV_CMD_REQUEST_MESSAGE, MAVLINK_MSG_ID_HOME_POSITION, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUPILOT_GUIDED, TUNNEL_PAYLOAD_LEN, LOST_RESULTS, REJECTED_RESULTS, ned_to_goto, position_to_ned, gripper_result_to_mav_result, command_long_fields, route_mavsdk_logs, MavsdkConnection, default_mavsdk_timeout,
)

__all__ = ["MavsdkVehicle", "connect_mavsdk_fleet", "MavsdkConnection", "SIGNING_UNSUPPORTED", "route_mavsdk_logs"]


# -- the vehicle ------------------------------------------------------------------------------------
class MavsdkVehicle(MavlinkActions):
    """UAV ``uav_id`` (= MAVLink system id) behind ``connection`` (a :class:`MavsdkConnection`
    or a URL; a URL gets a connection of its own, opened by :meth:`start`).

    Options as :class:`skymason.vehicles.mavlink.MavlinkVehicle` (``site_bricks`` the structure's brick
    ids in slot order, ``origin`` the geodetic site origin, default the home position, and a
    :class:`~skymason.vehicles.flight_profile.FlightProfile` or any of its fields), plus ``gripper``
    (``"direct"``: DO_GRIPPER through MavlinkDirect, exact ACK; ``"plugin"``: the Gripper plugin).
    """

    def __init__(
        self,
        connection: MavsdkConnection | str,
        uav_id: int,
        clock: Clock,
        *,
        site_bricks: Sequence[int] = (),
        origin: GeoOrigin | None = None,
        profile: FlightProfile | None = None,
        gripper: str = "direct",
        site_source: SiteSource | None = None,
        **options: float,
    ) -> None:
        if gripper not in ("direct", "plugin"):
            raise ValueError(f"gripper must be 'direct' or 'plugin', got {gripper!r}")
        p = apply_profile(self, profile, options, clock.speedup)
        if isinstance(connection, str):
            connection = MavsdkConnection(connection, timeout_s=default_mavsdk_timeout(p.ack_timeout_s, clock))
        self.conn = connection
        self.conn.acquire()
        self.clock = clock
        self.uav_id = uav_id
        self.origin = origin
        self.gripper_mode = gripper
        self.flavour: str | None = None
        self.warnings: list[str] = []  # what start-up noticed and worked around
        self.home: GeoOrigin | None = None
        self._system: Any = None
        self._telemetry: Any = None
        self._action: Any = None
        self._direct: Any = None
        self._param: Any = None
        self._gripper_plugin: Any = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._changed = asyncio.Event()
        self._last_heard = float("-inf")
        self._position: Any = None  # latest mavsdk Position
        self._armed = False
        self._battery_pct: float | None = None
        self._tunnel: list[Any] = []
        self._acks: dict[int, int] = {}  # command id -> MAV_RESULT of its last COMMAND_ACK
        self._connected = False
        self._hb_autopilot: int | None = None
        self._takeoff_alt_set = False
        self._boot_clocks = BootClockWatch()  # two autopilots as one system id (MAVSDK hides addresses)
        self._init_actions(site_bricks, site_source)
        self._named_ints: dict[str, tuple[int, int]] = {}  # NAMED_VALUE_INT name -> (value, arrival no.)
        self._ack_arrival: dict[int, int] = {}  # command -> arrival no. of its last COMMAND_ACK
        self._arrivals = 0  # COMMAND_ACKs and NAMED_VALUE_INTs received, in order
        self._set_up = False
        self._started = False
        self._ground_ready = False
        self._ready_deadline_s = 0.0
        self._closed = False

    # -- telemetry (MAVSDK callback thread -> loop) -------------------------------------------
    def _post(self, handler: Callable[[Any], None]) -> Callable[[Any, Any], None]:
        loop = self._loop
        assert loop is not None

        def callback(value: Any, _user_data: Any = None) -> None:
            try:
                loop.call_soon_threadsafe(handler, value)
            except RuntimeError:  # the loop is closed: nobody is listening any more
                pass

        return callback

    def _heard(self) -> None:
        self._last_heard = self.clock.now()
        self._changed.set()

    def _on_position(self, p: Any) -> None:
        self._position = p
        self._heard()

    def _on_home(self, h: Any) -> None:
        if math.isfinite(h.latitude_deg) and math.isfinite(h.longitude_deg):
            self.home = GeoOrigin(h.latitude_deg, h.longitude_deg, float(h.absolute_altitude_m))
        self._heard()

    def _on_armed(self, armed: bool) -> None:
        self._armed = bool(armed)
        self._heard()

    def _on_battery(self, b: Any) -> None:
        pct = b.remaining_percent
        self._battery_pct = float(pct) if pct is not None and math.isfinite(pct) and pct >= 0 else None
        self._heard()

    def _on_heartbeat(self, msg: Any) -> None:
        if msg.system_id != self.uav_id:
            return
        if msg.component_id == 1 and self._hb_autopilot is None:
            try:
                self._hb_autopilot = int(json.loads(msg.fields_json)["autopilot"])
            except (ValueError, KeyError, TypeError):
                pass
        self._heard()

    def _on_global_position(self, msg: Any) -> None:
        if msg.system_id != self.uav_id:
            return
        try:
            self._boot_clocks.feed(int(json.loads(msg.fields_json)["time_boot_ms"]), self.clock.now())
        except (ValueError, KeyError, TypeError):
            pass

    def _on_ack(self, msg: Any) -> None:
        if msg.system_id != self.uav_id or msg.target_system_id not in (0, self.conn.system_id):
            return
        try:
            f = json.loads(msg.fields_json)
            self._acks[int(f["command"])] = int(f["result"])
            self._arrivals += 1
            self._ack_arrival[int(f["command"])] = self._arrivals
        except (ValueError, KeyError, TypeError):
            return
        self._heard()

    def _on_named_int(self, msg: Any) -> None:
        if msg.system_id != self.uav_id:
            return
        try:
            f = json.loads(msg.fields_json)
            self._arrivals += 1
            self._named_ints[str(f["name"]).rstrip("\x00")] = (int(f["value"]), self._arrivals)
        except (ValueError, KeyError, TypeError):
            return
        self._heard()

    def _on_tunnel(self, msg: Any) -> None:
        if msg.system_id != self.uav_id:
            return
        try:
            f = json.loads(msg.fields_json)
            t = types.SimpleNamespace(payload_type=int(f["payload_type"]), payload_length=int(f["payload_length"]),
                                      payload=bytes(f["payload"]))
        except (ValueError, KeyError, TypeError):
            return
        self._tunnel.append(t)
        if len(self._tunnel) > 64:
            del self._tunnel[:-64]
        self._heard()

    def _on_connected(self, connected: bool) -> None:
        self._connected = bool(connected)

    # -- helpers -------------------------------------------------------------------------------
    def _check_alive(self) -> None:
        if self.clock.now() - self._last_heard > self.link_timeout_s:
            raise VehicleLost(self.uav_id, f"no telemetry for {self.link_timeout_s:g} s")
        self._check_grounded(self._armed)

    def _translate(self, exc: BaseException, what: str) -> VehicleError:
        """A MAVSDK exception as a skymason one (VehicleLost if no answer came)."""
        result = getattr(exc, "result", None)
        name = getattr(result, "name", "")
        if name in LOST_RESULTS:
            return VehicleLost(self.uav_id, f"{what}: no answer ({name})")
        if name in REJECTED_RESULTS:
            return CommandRejected(self.uav_id, f"{what} rejected ({name})")
        if isinstance(exc, RuntimeError) and self._closed:
            return VehicleError(self.uav_id, f"{what}: the vehicle is closed")
        return VehicleError(self.uav_id, f"{what} failed: {exc}")

    async def _call(self, what: str, fn: Callable[..., Any], *args: Any) -> Any:
        """Run a blocking MAVSDK call on the connection's pool while watching for silence."""
        if self._closed:
            raise VehicleError(self.uav_id, f"{what}: the vehicle is closed")
        try:
            fut = self.conn.submit(fn, *args)
        except VehicleError:
            raise VehicleError(self.uav_id, f"{what}: the connection is closed") from None
        while not fut.done():
            try:
                async with self.clock.fail_after(0.25):
                    await asyncio.shield(fut)
            except TimeoutError:
                # check silence after waiting, not before: telemetry queued while the loop was
                # busy elsewhere has been delivered by now, a stall of ours is not a lost vehicle
                if self._set_up:
                    self._check_alive()
                continue
            except Exception:
                break
        exc = fut.exception()
        if exc is not None:
            err = self._translate(exc, what)
            if isinstance(err, VehicleLost):
                await self.clock.sleep(0)  # let queued telemetry in first
                self._check_alive()  # silent: say so; else the ACK was lost, as pymavlink's adapter
            raise err from None
        return fut.result()

    async def _until(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Wait for ``predicate`` on the telemetry; VehicleLost on silence, VehicleError on timeout."""
        deadline = self.clock.now() + timeout_s
        while True:
            if predicate():
                return
            # wait first, check silence after (as the pymavlink adapter): telemetry queued while
            # the loop was busy elsewhere arrives during the wait
            self._changed.clear()
            try:
                async with self.clock.fail_after(max(0.0, min(deadline - self.clock.now(), 0.5))):
                    await self._changed.wait()
            except TimeoutError:
                pass
            if predicate():
                return
            self._check_alive()
            if deadline - self.clock.now() <= 0:
                raise VehicleError(self.uav_id, f"timed out after {timeout_s:g} s waiting for {what}")

    async def _command_long(self, command: int, params: Sequence[float], what: str, retries: int = 5,
                            rounds: int = 4) -> int:
        """COMMAND_LONG sent with ``MavlinkDirect.send_message``, its COMMAND_ACK awaited here;
        returns the final ACK's MAV_RESULT.

        Not ``MavlinkDirect.send_command``: that one retransmits with ``confirmation`` still 0,
        so an autopilot whose ACK was lost executes the command again (a second release of a
        placed brick is DENIED: "the brick fell"). As the pymavlink adapter, a resend here
        counts ``confirmation`` up, and a resent command is not executed twice. As there,
        ``retries`` resends a round and, while telemetry still flows, up to ``rounds`` rounds
        (``confirmation`` goes on counting): a lossy link is not a lost vehicle. And as there
        (:meth:`~skymason.vehicles.mavlink_link.MavlinkLink.command`), an IN_PROGRESS answer
        (PX4's gripper) stops the resends and the next final answer is the result, awaited up
        to :data:`~skymason.vehicles.mavlink_link.IN_PROGRESS_TIMEOUT_S`; a TEMPORARILY_REJECTED
        then answers a duplicate and is not the result (nor, for up to
        :data:`~skymason.vehicles.mavlink_link.DUPLICATE_WAIT_S`, one to a resent command).
        """
        from mavsdk.plugins.mavlink_direct import MavlinkMessage

        from skymason.vehicles.mavlink_link import DUPLICATE_WAIT_S, IN_PROGRESS_TIMEOUT_S

        attempt, start = -1, self.clock.now()
        # at least the link time-out's worth of rounds (wall-floored): a busy machine that
        # delays the ACKs makes a slower command, not a failed one
        while attempt + 1 < (retries + 1) * rounds or self.clock.now() - start < self.link_timeout_s:
            attempt += 1
            if attempt and attempt % (retries + 1) == 0:
                self._check_alive()  # a round without an ACK: go on only while the vehicle is heard
            self._acks.pop(command, None)
            msg = MavlinkMessage(message_name="COMMAND_LONG", system_id=0, component_id=0, target_system_id=self.uav_id,
                                 target_component_id=1,
                                 fields_json=json.dumps(command_long_fields(self.uav_id, command, params, min(255, attempt))))
            await self._call(what, self._direct.send_message, msg)
            try:
                await self._until(lambda: command in self._acks, self.ack_timeout_s, f"the COMMAND_ACK of {what}")
            except VehicleLost:
                raise
            except VehicleError:
                continue
            r = self._acks[command]
            if r == MAV_RESULT_IN_PROGRESS:
                final = await self._final_ack(command, IN_PROGRESS_TIMEOUT_S, what)
                if final is None:
                    continue  # no final answer: ask again (a command done meanwhile is answered at once)
                return final
            if r == MAV_RESULT_TEMPORARILY_REJECTED and attempt > 0:
                final = await self._final_ack(command, DUPLICATE_WAIT_S, what)
                return r if final is None else final
            return r
        self._check_alive()
        raise VehicleError(self.uav_id, f"no COMMAND_ACK for {what} although the vehicle is heard")

    async def _final_ack(self, command: int, wait_s: float, what: str) -> int | None:
        """The MAV_RESULT of the next COMMAND_ACK of ``command`` (after the latest) that is
        neither IN_PROGRESS nor TEMPORARILY_REJECTED, within ``wait_s`` mission seconds; None
        if none came. VehicleLost if the vehicle falls silent meanwhile."""
        seen = self._ack_arrival.get(command, 0)
        skip = (MAV_RESULT_IN_PROGRESS, MAV_RESULT_TEMPORARILY_REJECTED)

        def final() -> bool:
            return self._ack_arrival.get(command, 0) > seen and self._acks.get(command) not in skip

        try:
            await self._until(final, wait_s, f"the final COMMAND_ACK of {what}")
        except VehicleLost:
            raise
        except VehicleError:
            return None
        return self._acks[command]

    def _ned(self) -> Ned | None:
        p = self._position
        if p is None or self.origin is None:
            return None
        return position_to_ned(self.origin, p.latitude_deg, p.longitude_deg, float(p.absolute_altitude_m))

    # -- set-up ------------------------------------------------------------------------------
    async def _find_system(self) -> Any:
        deadline = self.clock.now() + self.connect_timeout_s
        uav = self.uav_id

        def find() -> Any:
            for s in self.conn.systems():
                try:
                    if s.get_system_id() == uav and s.has_autopilot():
                        return s
                except RuntimeError:  # destroyed meanwhile
                    continue
            return None

        while True:
            s = await self.conn.run(find)
            if s is not None:
                return s
            if self.clock.now() >= deadline:
                wrong = wrong_id_message(self.uav_id, self.conn.url, await self.conn.run(self.conn.heard_ids))
                if wrong is not None:  # another vehicle answers there: a set-up error, not a silent vehicle
                    raise VehicleError(self.uav_id, wrong)
                raise VehicleLost(self.uav_id, f"no autopilot with system id {self.uav_id} within "
                                               f"{self.connect_timeout_s:g} s on {self.conn.url}")
            await self.clock.sleep(min(0.5, 0.05 * self.clock.speedup))

    async def _setup(self) -> None:
        """Connect, find the system, create the plugins and subscribe (once)."""
        if self._set_up:
            return
        from mavsdk.plugins.action import Action
        from mavsdk.plugins.gripper import Gripper
        from mavsdk.plugins.mavlink_direct import MavlinkDirect
        from mavsdk.plugins.param import Param
        from mavsdk.plugins.telemetry import Telemetry

        self._loop = asyncio.get_running_loop()
        await self.conn.open()
        system = await self._find_system()
        self._system = system
        run = self.conn.run
        self._telemetry = await run(Telemetry, system)
        self._action = await run(Action, system)
        self._direct = await run(MavlinkDirect, system)
        self._param = await run(Param, system)
        if self.gripper_mode == "plugin":
            self._gripper_plugin = await run(Gripper, system)
        t, d = self._telemetry, self._direct

        def subscribe() -> None:
            t.subscribe_position(self._post(self._on_position))
            t.subscribe_home(self._post(self._on_home))
            t.subscribe_armed(self._post(self._on_armed))
            t.subscribe_battery(self._post(self._on_battery))
            d.subscribe_message("HEARTBEAT", self._post(self._on_heartbeat))
            d.subscribe_message("GLOBAL_POSITION_INT", self._post(self._on_global_position))
            d.subscribe_message("TUNNEL", self._post(self._on_tunnel))
            d.subscribe_message("COMMAND_ACK", self._post(self._on_ack))
            d.subscribe_message("NAMED_VALUE_INT", self._post(self._on_named_int))
            system.subscribe_is_connected(self._post(self._on_connected))

        await run(subscribe)
        self._connected = True
        self._set_up = True
        # the system was just heard (discovery): the silence watchdog starts now
        if self._last_heard == float("-inf"):
            self._heard()
        # the flavour from the autopilot's HEARTBEAT, as the pymavlink adapter (MAVSDK's
        # autopilot_type() says GENERIC until it has seen one)
        await self._until(lambda: self._hb_autopilot is not None, self.connect_timeout_s, "a heartbeat")
        assert self._hb_autopilot is not None  # (just waited for)
        self.flavour = flavour_of(self._hb_autopilot)
        if self.flavour == "generic":
            self.warnings.append(f"HEARTBEAT says MAV_AUTOPILOT {self._hb_autopilot} (neither PX4 nor ArduPilot): "
                                 "no mode switches, a plain take-off")
            log.warning("UAV %d: %s", self.uav_id, self.warnings[-1])

    async def start(self) -> None:
        """:meth:`connect`, then arm and take off."""
        if self._started:
            return
        await self.connect()
        await self._arm_and_take_off(self._ready_deadline_s)
        self._started = True

    async def connect(self) -> None:
        """On the ground: the system, telemetry rates, the home position, a position, the
        duplicate-id watch; no arming."""
        if self._ground_ready:
            return
        await self._setup()
        t = self._telemetry
        for what, fn, hz in (("set position rate", t.set_rate_position, 10.0), ("set home rate", t.set_rate_home, 1.0)):
            try:
                await self._call(what, fn, hz)
            except CommandRejected:
                pass  # keep the autopilot's own rate
        if self.origin is None:
            # streamed HOME_POSITION may be slow (0.5 Hz on PX4, wall-capped on the mock): ask for it
            deadline = self.clock.now() + 10.0
            while self.home is None:
                await self._command_long(MAV_CMD_REQUEST_MESSAGE, (MAVLINK_MSG_ID_HOME_POSITION,), "request home position")
                try:
                    await self._until(lambda: self.home is not None, min(2.0, max(0.1, deadline - self.clock.now())),
                                      "the home position")
                except VehicleLost:
                    raise
                except VehicleError:
                    if self.clock.now() >= deadline:
                        raise VehicleError(self.uav_id, "timed out after 10 s waiting for the home position") from None
            self.origin = self.home
        await self._until(lambda: self._position is not None, 10.0, "a position")
        await self._watch_for_duplicates()  # MAVSDK hides addresses: the boot clocks tell
        self._ready_deadline_s = self.clock.now() + self.ready_timeout_s
        self._ground_ready = True

    # -- the MAVLink primitives of MavlinkActions --------------------------------------------
    async def _set_mode(self, mode: str) -> None:
        """PX4 Hold through ``Action.hold``; ArduPilot GUIDED through a raw DO_SET_MODE (MAVSDK
        has no GUIDED)."""
        if mode == "hold":
            await self._call("set Hold mode", self._action.hold)
            return
        r = await self._command_long(MAV_CMD_DO_SET_MODE, (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUPILOT_GUIDED),
                                     "set GUIDED mode")
        if r != MAV_RESULT_ACCEPTED:
            raise CommandRejected(self.uav_id, f"set GUIDED mode rejected (MAV_RESULT {r})")

    async def _arm(self) -> None:
        await self._call("arm", self._action.arm)

    async def _take_off(self) -> None:
        """``Action.takeoff``, after setting the take-off altitude (relative to home) to put the
        vehicle ``flight_alt_m`` above the site origin: a parameter write, best effort (the
        climb is accepted at the autopilot's own height too)."""
        assert self.origin is not None  # (start() waits for the origin before flying)
        if not self._takeoff_alt_set:
            home_alt = self.home.alt_m if self.home is not None else self.origin.alt_m
            try:
                await self._call("set take-off altitude", self._action.set_takeoff_altitude,
                                 self.flight_alt_m + self.origin.alt_m - home_alt)
            except VehicleLost:
                raise
            except VehicleError as exc:
                self.warnings.append(str(exc))
            self._takeoff_alt_set = True
        await self._call("take off", self._action.takeoff)

    def _ready(self) -> bool:
        return self.origin is not None and self._set_up

    async def wait_until(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
        await self._until(predicate, timeout_s, what)

    async def _send_goto(self, target: Ned, deadline_s: float) -> None:
        """``Action.goto_location`` (DO_REPOSITION); MAVSDK's own retries all unanswered while
        telemetry flows is a lossy link, not a lost vehicle: arrival tells, the goto is resent."""
        assert self.origin is not None  # (fly_to refuses to fly before the origin is known)
        lat, lon, alt = ned_to_goto(self.origin, target)
        try:
            await self._call("goto", self._action.goto_location, lat, lon, alt, math.nan)
        except VehicleLost:
            self._check_alive()
            if self.clock.now() >= deadline_s:
                raise

    async def _read_param(self, name: str) -> float | None:
        """A float parameter through the Param plugin (best effort: None if it is not answered).
        MAVSDK reports an unanswered read as TIMEOUT, which :meth:`_translate` takes for a lost
        vehicle; ArduPilot answers no PARAM_REQUEST_READ for a name it does not have, so a
        vehicle still heard from has just not got the parameter (lost only if it is silent)."""
        try:
            return float(await self._call(f"read {name}", self._param.get_param_float, name))
        except VehicleLost:
            self._check_alive()
            return None
        except VehicleError:
            return None

    def _boot_clock(self) -> BootClockWatch:
        return self._boot_clocks

    def _grasp_report(self) -> tuple[int, int, int] | None:
        v = self._named_ints.get(GRASP_SENSOR_NAME)
        return None if v is None else (v[0], v[1], self._ack_arrival.get(MAV_CMD_DO_GRIPPER, 0))

    async def send_tunnel(self, payload_type: int, payload: bytes) -> None:
        from mavsdk.plugins.mavlink_direct import MavlinkMessage

        if not self._set_up:
            raise VehicleError(self.uav_id, "not started")
        fields = {"target_system": self.uav_id, "target_component": 1, "payload_type": payload_type,
                  "payload_length": len(payload),
                  "payload": list(payload) + [0] * (TUNNEL_PAYLOAD_LEN - len(payload))}
        msg = MavlinkMessage(message_name="TUNNEL", system_id=0, component_id=0, target_system_id=self.uav_id,
                             target_component_id=1, fields_json=json.dumps(fields))
        await self._call("TUNNEL", self._direct.send_message, msg)

    def take_tunnel(self) -> list[Any]:
        got, self._tunnel = self._tunnel, []
        return got

    # -- gripper -----------------------------------------------------------------------------
    async def _gripper(self, action: int) -> int:
        """One DO_GRIPPER; returns its MAV_RESULT."""
        what = "gripper grab" if action == GRIPPER_ACTION_GRAB else "gripper release"
        if self.gripper_mode == "direct":
            return await self._command_long(MAV_CMD_DO_GRIPPER, (1, action), what)
        from mavsdk.plugins.gripper import GripperError, GripperResult

        fn = self._gripper_plugin.grab if action == GRIPPER_ACTION_GRAB else self._gripper_plugin.release

        def grip() -> Any:  # on the pool
            try:
                fn(1)
                return GripperResult.SUCCESS
            except GripperError as exc:
                return exc.result

        res = await self._call(what, grip)
        r = gripper_result_to_mav_result(res)
        if r is None:
            self._check_alive()
            raise VehicleLost(self.uav_id, f"{what}: no answer ({getattr(res, 'name', res)})")
        return r

    async def health(self) -> Health:
        now = self.clock.now()
        alive = now - self._last_heard <= self.link_timeout_s and not self._closed
        return Health(self.uav_id, alive, self._armed, self._ned(), self._last_heard, self._battery_pct, self._holding)

    async def land(self) -> None:
        self._landing = True  # disarmed from now on is landed, not grounded by a failsafe
        try:
            await self._call("return to launch", self._action.return_to_launch)
        except VehicleError:
            pass

    async def land_here(self) -> None:
        """Action.land: NAV_LAND where the vehicle is (no return climb)."""
        self._landing = True
        try:
            await self._call("land", self._action.land)
        except VehicleError:
            pass

    async def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._started = False
        await self.conn.release()

    def __repr__(self) -> str:
        return f"MavsdkVehicle(uav_id={self.uav_id}, url={self.conn.url!r}, flavour={self.flavour})"


async def connect_mavsdk_fleet(urls: Sequence[str], clock: Clock, *, site_bricks: Sequence[int],
                               **opts: Any) -> list[MavsdkVehicle]:
    """Open the MAVSDK connections of a fleet: vehicle k (1..N) is system k on ``urls[k-1]``.

    Vehicles on the same URL share one connection (one ``Mavsdk`` instance). The vehicles are
    not started (``start()`` finds, arms and takes off each). ``opts`` go to
    :class:`MavsdkVehicle`; ``mavsdk_timeout_s`` (wall seconds) overrides
    :func:`default_mavsdk_timeout`. Raises :class:`~skymason.vehicles.base.VehicleError` if a
    connection cannot be opened (after closing the others).
    """
    timeout_s = opts.pop("mavsdk_timeout_s", None)
    if timeout_s is None:
        timeout_s = default_mavsdk_timeout(opts.get("ack_timeout_s", 1.5), clock)
    conns: dict[str, MavsdkConnection] = {}
    vehicles: list[MavsdkVehicle] = []
    try:
        for k, url in enumerate(urls, start=1):
            conn = conns.get(url)
            if conn is None:
                conn = conns[url] = MavsdkConnection(url, timeout_s=timeout_s)
                try:
                    await conn.open()
                except VehicleError as exc:
                    raise VehicleError(k, str(exc).split(": ", 1)[-1]) from None
            vehicles.append(MavsdkVehicle(conn, k, clock, site_bricks=site_bricks, **opts))
    except BaseException:
        for v in vehicles:
            await v.close()
        for c in conns.values():
            await c.close()
        raise
    return vehicles

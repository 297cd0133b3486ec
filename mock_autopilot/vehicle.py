"""The sans-IO mock vehicle: a MAVLink 2 multicopter state machine fed bytes and time.

:class:`MockVehicle` holds everything one simulated UAV is: kinematics, flight mode, gripper,
parameters, mission, faults. It performs no I/O and reads no clock. Its state is
:class:`~skymason.mock_autopilot.vehicle_state.VehicleState`; its behaviour comes from four
mixins, one room each: :mod:`~skymason.mock_autopilot.telemetry`,
:mod:`~skymason.mock_autopilot.flight`, :mod:`~skymason.mock_autopilot.mission_execution` and
:mod:`~skymason.mock_autopilot.commands`; this module parses what arrives and dispatches it.
The driver hands it

- ``receive_bytes(datagram, now_s)``: one received UDP datagram (one or more MAVLink 1/2
  packets; a truncated packet at the end of a datagram is discarded), and
- ``tick(now_s)``: "time has passed"; call it at (or after) ``next_deadline()``,

and both return the datagrams to send (``list[bytes]``, one MAVLink 2 packet each). ``now_s``
is *sim time* in seconds (monotonic; the fleet's sim clock starts at 0). All physics and
telemetry rates are in sim time, so a driver running the clock K times faster than the wall
clock gets SITL's speed-factor behaviour. Two things are expressed in *wall* seconds and
converted with ``VehicleConfig.speedup``: the per-stream wall-rate caps and protocol timeouts
(mission item re-requests), because they protect the CPU and the peer, which live in wall time.

Identity: system id ``config.system_id``, component 1 (MAV_COMP_ID_AUTOPILOT1), MAV_TYPE_QUADROTOR.
Messages whose ``target_system`` is neither 0 (broadcast) nor this vehicle, or whose
``target_component`` is neither 0 nor 1, are ignored.

Frames and units: local NED metres around the site origin (= HOME_POSITION of every vehicle
of a fleet, also sent as GPS_GLOBAL_ORIGIN); global positions via :mod:`skymason.vehicles.geo`.

Commands (COMMAND_LONG and COMMAND_INT alike, each answered by one COMMAND_ACK):
ARM_DISARM (disarm in the air only with param2 = 21196), NAV_TAKEOFF (PX4: param7 AMSL or NaN
-> MIS_TAKEOFF_ALT; ArduPilot: param7 metres above home, GUIDED mode required), NAV_LAND,
NAV_RETURN_TO_LAUNCH (to the closest of the vehicle's spawn point and the uploaded rally
points), DO_SET_MODE,
DO_REPOSITION, MISSION_START, DO_SET_MISSION_CURRENT, DO_PAUSE_CONTINUE, DO_CHANGE_SPEED,
DO_GRIPPER (see :mod:`skymason.mock_autopilot.gripper`), REQUEST_MESSAGE, SET_MESSAGE_INTERVAL,
REQUEST_AUTOPILOT_CAPABILITIES, GET_HOME_POSITION, INJECT_FAILURE (GPS, battery, RC and
datalink loss, motor: see :mod:`~skymason.mock_autopilot.safety`). Anything else gets
MAV_RESULT_UNSUPPORTED. A COMMAND_LONG with ``confirmation > 0`` identical (sender, command,
params) to the last executed one is a client resend: it gets the same ACK again and is not
executed twice (the answer is cached per (sender, command); requests for messages are
executed again, as what they ask for may have been lost too). COMMAND_INT has no
confirmation counter and is executed every time; the supported commands are safe to repeat
(GRAB while holding is a no-op).

Setpoints (flown in PX4 Offboard / ArduPilot GUIDED, see :mod:`~skymason.mock_autopilot.flight`):
SET_POSITION_TARGET_LOCAL_NED (frames LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED, BODY_OFFSET_NED,
BODY_FRD; body-frame velocities rotated by the yaw) and SET_POSITION_TARGET_GLOBAL_INT: per axis
group a position, a velocity (flown at exactly that speed) or an acceleration (integrated into
the velocity from one setpoint to the next); position + velocity flies to the position (the
velocity is feed-forward, not flown); yaw or yaw rate. SET_ATTITUDE_TARGET is a kinematic target:
tilt -> horizontal velocity, thrust -> climb or descent (0.5 hovers), body yaw rate -> yaw rate.
MANUAL_CONTROL moves the vehicle in PX4 POSCTL/ALTCTL and ArduPilot LOITER/ALT_HOLD/POSHOLD at
the configured speeds. Velocity-type setpoints and sticks time out (``setpoint_timeout_s``,
``manual_timeout_s``: PX4 0.5 s, ArduPilot 3 s, at least 0.5 s wall) and the vehicle holds.
What is not flown (another mode, disarmed, an unknown frame, every field ignored, a force or
actuator setpoint, RC_CHANNELS_OVERRIDE) is said in a STATUSTEXT, at most once per sim second
per reason; a PX4 setpoint sent before Offboard is flown on switching to it, if still fresh.

Simplifications (documented on purpose): no pre-flight auto-disarm and no offboard-loss
failsafe other than holding (both would fire at high speed-ups with clients streaming in wall
time); arming is allowed in every mode but LAND/RTL. The geofence, rally points, injected
failures and the failsafes they trigger are :mod:`~skymason.mock_autopilot.safety` and
:mod:`~skymason.mock_autopilot.geofence`; ``mock_autopilot/README.md`` has a table of every
command and message, what it does and what it refuses."""

from __future__ import annotations

import math
from typing import Any

from skymason.vehicles.site_protocol import SITE_REQUEST_PAYLOAD_TYPE

from skymason.mock_autopilot.vehicle_config import M, AUTOPILOTS, PROFILES, FORCE_DISARM_MAGIC, DEFAULT_STREAMS, GRASP_SENSOR_NAME, VehicleConfig
from skymason.mock_autopilot.commands import CommandsMixin
from skymason.mock_autopilot.flight import FlightMixin
from skymason.mock_autopilot.mission_execution import MissionMixin
from skymason.mock_autopilot.telemetry import TelemetryMixin

__all__ = ['VehicleConfig', 'MockVehicle', 'AUTOPILOTS', 'DEFAULT_STREAMS', 'FORCE_DISARM_MAGIC', 'PROFILES', 'GRASP_SENSOR_NAME']


class MockVehicle(CommandsMixin, MissionMixin, FlightMixin, TelemetryMixin):
    """One simulated multicopter speaking MAVLink 2 (sans-IO; see the module docstring).

    ``site`` is the construction site shared by the fleet; ``now_s`` the sim time of boot.
    ``wall_clock`` (Unix seconds, default :func:`time.time`) is read only for MAVLink 2
    signing timestamps, which the protocol defines in wall time.
    """

    def receive_bytes(self, data: bytes, now_s: float, *, from_link: bool = True) -> list[bytes]:
        """Handle one received datagram at sim time ``now_s``; returns the datagrams to send.

        ``from_link``: the datagram came from an address this vehicle's links are configured
        for (its client or ground-station link; the UDP driver tells). Without signing, only
        such datagrams may write parameters or (with ``allow_fault_injection``) inject
        failures. With signing, only validly signed packets are handled at all, and they may.
        After the call, :attr:`last_datagram_valid` / :attr:`last_datagram_signed` count the
        datagram's accepted (and signed) MAVLink packets.
        """
        self.last_datagram_valid = self.last_datagram_signed = 0
        self._advance(now_s)
        if self.is_silent(now_s):
            self._out.clear()
            return []
        if self._loss and self._loss_rng.random() < self._loss:
            return self._flush(now_s)
        verifier = self._verifier
        for msg in self._parse(data):
            if verifier is not None:
                if verifier.check(msg) != "ok":
                    continue  # unsigned, badly signed, replayed or stale: dropped (counted)
                self.last_datagram_signed += 1
            self.last_datagram_valid += 1
            self._src_signed = verifier is not None
            self._src_trusted = self._src_signed or (verifier is None and from_link)
            try:
                self._handle(msg, now_s)
            except Exception:  # a malformed field in a well-formed packet: ignore the message
                self.errors["handler"] += 1
                continue
        self._src_trusted, self._src_signed = True, False
        return self._flush(now_s)

    def tick(self, now_s: float) -> list[bytes]:
        """Advance to sim time ``now_s``; returns due telemetry and events as datagrams.

        Never raises on the vehicle's own state: a telemetry builder that fails is counted
        (:attr:`errors`) and the other streams go on."""
        self._advance(now_s)
        if self.airspace is not None:
            self._report_airspace(now_s)
        for msg in self.mission.poll(now_s):
            self._emit(msg)
        for s in self._streams:
            if s.due <= now_s:
                try:
                    s.build()
                except Exception:
                    self.errors["build"] += 1
                s.due += s.interval
                if s.due <= now_s:
                    s.due = now_s + s.interval
        if self.is_silent(now_s):
            self._out.clear()
            return []
        return self._flush(now_s)

    def next_deadline(self) -> float:
        """Sim time at which :meth:`tick` should next be called (``inf`` once crashed)."""
        if self.crashed:
            return math.inf
        d = min(s.due for s in self._streams)
        d = min(d, self._disarm_at, self._crash_at, self.mission.deadline(), self._item_hold_until, self._control_until)
        if self._outages:
            d = min(d, self._outages[0][0])
        if self.armed and not self.kin.at_target():
            d = min(d, self._t + self.kin.time_to_target())
        return d

    def _parse(self, data: bytes) -> list[Any]:
        rx = self._rx
        rx.buf = bytearray()
        rx.buf_index = 0
        rx.expected_length = M.HEADER_LEN_V1 + 2
        rx.have_prefix_error = False
        msgs: list[Any] = []
        chunk: bytes = bytes(data)
        for _ in range(256):
            try:
                m = rx.parse_char(chunk)
            except Exception:  # pymavlink raises assorted errors on hostile input
                break
            chunk = b""
            if m is None:
                break
            if m.get_type() != "BAD_DATA":
                msgs.append(m)
        return msgs

    # ---------------------------------------------------------------- handlers ------
    def _targets_me(self, msg: Any) -> bool:
        ts = getattr(msg, "target_system", 0)
        if ts not in (0, self.system_id):
            return False
        tc = getattr(msg, "target_component", 0)
        return tc in (0, M.MAV_COMP_ID_AUTOPILOT1)

    def _handle(self, msg: Any, now_s: float) -> None:
        t = msg.get_type()
        if t == "HEARTBEAT" or t == "COMMAND_ACK":
            return
        if not self._targets_me(msg):
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if t == "COMMAND_LONG":
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            # a resend (confirmation > 0) of the command last executed for this (sender, command)
            # with the same parameters: its ACK was lost; answer it again, do not execute twice
            ckey = (src, msg.command)
            cached = self._cmd_cache.get(ckey) if msg.command not in _ANSWER_AGAIN else None
            if (msg.confirmation > 0 and cached is not None and _same_params(cached[0], p)
                    and now_s - cached[2] <= self._cmd_cache_s):
                self._cmd_cache[ckey] = (cached[0], cached[1], now_s)
                self._ack(msg.command, cached[1], src)
                return
            result = self._command(msg.command, p, M.MAV_FRAME_GLOBAL, False, src, now_s)
            self._cmd_cache.pop(ckey, None)
            self._cmd_cache[ckey] = (p, result, now_s)
            if len(self._cmd_cache) > 64:
                self._cmd_cache.pop(next(iter(self._cmd_cache)))
        elif t == "COMMAND_INT":
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
            self._command(msg.command, p, msg.frame, True, src, now_s)
        elif t == "SET_POSITION_TARGET_LOCAL_NED":
            self._setpoint_local(msg)
        elif t == "SET_POSITION_TARGET_GLOBAL_INT":
            self._setpoint_global(msg)
        elif t == "SET_ATTITUDE_TARGET":
            self._attitude_target(msg)
        elif t == "MANUAL_CONTROL":
            if msg.target in (0, self.system_id):
                self._manual_control(msg)
        elif t == "SET_ACTUATOR_CONTROL_TARGET":
            self._refuse("actuator", "Actuator control not supported")
        elif t == "RC_CHANNELS_OVERRIDE":
            if any(0 < getattr(msg, f"chan{i}_raw", 0) < 65534 for i in range(1, 19)):
                self._refuse("rc-override", "RC override not flown: use MANUAL_CONTROL")
        elif t.startswith("MISSION_"):
            if t == "MISSION_SET_CURRENT":
                self._set_mission_current(msg.seq)
                return
            for out in self.mission.handle(msg, src, now_s):
                self._emit(out)
            if self.mission.changed:
                self._mission_changed()
        elif t == "PARAM_REQUEST_LIST":
            for i in range(len(self.params)):
                self._param_value(i)
        elif t == "PARAM_REQUEST_READ":
            idx = msg.param_index if msg.param_index >= 0 else self.params.index_of(_param_name(msg.param_id))
            if idx is not None and 0 <= idx < len(self.params):
                self._param_value(idx)
        elif t == "PARAM_SET":
            name = _param_name(msg.param_id)
            if name in self.params:
                if not self._src_trusted:  # unsigned from an address the links are not configured for
                    self.refused["PARAM_SET"] += 1
                elif math.isfinite(msg.param_value):
                    self.params.set_from_wire(name, msg.param_value, msg.param_type)
                    self._apply_params()
                index = self.params.index_of(name)
                assert index is not None  # (name in self.params)
                self._param_value(index)  # the value now (unchanged if refused)
        elif t == "SET_MODE":
            mode = self.modes.from_custom_mode(msg.custom_mode)
            result = M.MAV_RESULT_DENIED if mode is None else self._set_mode(mode)
            self._ack(M.MAVLINK_MSG_ID_SET_MODE, result, src)
        elif t == "TUNNEL":
            if msg.payload_type == SITE_REQUEST_PAYLOAD_TYPE:
                self._build_site_state()
        elif t == "TIMESYNC":
            if msg.tc1 == 0:
                self._emit(self._mav.timesync_encode(int(now_s * 1e9), msg.ts1))

    # ------------------------------------------------------------------ params ------
    def _param_value(self, index: int) -> None:
        spec = self.params.specs[index]
        self._emit(self._mav.param_value_encode(spec.name.encode(), self.params.wire_value(index), spec.ptype, len(self.params), index))


_ANSWER_AGAIN = frozenset({M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_GET_HOME_POSITION,
                           M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES})
"""Requests executed again on every resend: they change nothing, and what they ask for may
have been lost with the ACK."""


def _same_params(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    """Two parameter tuples are one command's (NaN equals NaN: "not used" in both)."""
    return all(x == y or (x != x and y != y) for x, y in zip(a, b))


def _param_name(raw: Any) -> str:
    if isinstance(raw, (bytes, bytearray)):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]

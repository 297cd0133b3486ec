"""The site process: a construction site that any autopilot can build, over MAVLink.

Real firmware knows nothing of bricks: its DO_GRIPPER ACK says only that the servo moved. A
:class:`SiteProcess` is what a site camera and the bricks would be. It *watches* each vehicle
on a MAVLink link of its own and decides every grasp and release with the work site's model
(:class:`~skymason.worksite.model.WorkSite`) from what it observes: the vehicle's position
(GLOBAL_POSITION_INT, converted to local NED metres about the geodetic site ``origin``, the
gripper point ``gripper_offset_m`` below it) and its gripper servo going to the grab or the
release PWM (SERVO_OUTPUT_RAW, output :attr:`GripperServo.output`). It *serves*, on its own
system id (:data:`~skymason.vehicles.site_protocol.SITE_SYSTEM_ID`, 251), what a site camera
would: the site observation (the TUNNEL site protocol of :mod:`skymason.vehicles.site_protocol`:
the state on request, every ``report_period_s`` and after each placement) and a grasp
sensor per UAV (NAMED_VALUE_INT ``GRASP<k>``, right after each gripper move it saw, and
periodically).

Links (pymavlink connection strings, :mod:`skymason.vehicles.mavlink_link`):

``watch`` (one or more)
    where the vehicles' telemetry arrives, normally ``udpin:127.0.0.1:PORT``: ArduCopter SITL
    started with ``--serial1 udpclient:127.0.0.1:PORT`` (its SERIAL1 a second MAVLink port,
    every instance may send to the same PORT: they are told apart by system id); skymason's
    mock autopilot with ``--gcs-port PORT`` (:class:`~skymason.mock_autopilot.fleet.MockFleet`
    ``gcs_port=PORT``). For every vehicle heard (an autopilot HEARTBEAT) the site asks, with
    MAV_CMD_SET_MESSAGE_INTERVAL, for GLOBAL_POSITION_INT and SERVO_OUTPUT_RAW at
    ``position_hz`` / ``servo_hz`` (asked again every ``reask_s``: a rebooted SITL forgets).
``serve``
    where a mission reads the site, normally ``udpout:127.0.0.1:PORT2`` with the mission
    listening on ``udpin:127.0.0.1:PORT2`` (``skymason run --site udpin:127.0.0.1:PORT2``);
    the site answers TUNNEL site requests there, from whichever address they come.

The gripper (ArduPilot, AP_Gripper servo type: ``GRIP_ENABLE 1``, ``GRIP_TYPE 1``,
``SERVO8_FUNCTION 28`` as in ArduPilot's ``gripper.parm``): the servo sits at ``GRIP_NEUTRAL``
(1500) at boot, at ``GRIP_GRAB`` (1900) after a grab and ``GRIP_RELEASE`` (1100) after a release
(AP_Gripper.cpp's defaults; :class:`GripperServo` takes others). A PWM nearer the grab PWM than
to the release and neutral ones is *closed*; anything else (neutral, release) *open*; 0 and
65535 (output unused) say nothing.

Hostile input: a message the site cannot use (a position out of range, a PWM field missing) is
refused with one log line, never a traceback (:attr:`~skymason.vehicles.mavlink_link.MavlinkLink.on_message`).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from skymason.planner.geometry import Ned
from skymason.planner.separation import Separation, SeparationMonitor
from skymason.vehicles.clock import Clock
from skymason.vehicles.geo import GeoOrigin, global_to_ned
from skymason.vehicles.mavlink_link import MavlinkLink, SystemState
from skymason.vehicles.site_protocol import (SITE_REQUEST_PAYLOAD_TYPE, SITE_SYSTEM_ID, encode_site_grasp,
                                             encode_site_state_from_flags, pad_payload, site_grasp_name,
                                             SITE_STATE_PAYLOAD_TYPE)
from skymason.worksite.errors import SiteError
from skymason.worksite.model import GripperOutcome, GripperResult, WorkSite

__all__ = ["SiteProcess", "GripperServo", "SiteEvent"]

logger = logging.getLogger(__name__)

M = mavlink2
_GCS = M.MAV_TYPE_GCS


@dataclass(frozen=True, slots=True)
class GripperServo:
    """Where and how a vehicle's gripper servo shows on SERVO_OUTPUT_RAW: ``output`` 1..16
    (ArduPilot's SERVOn with SERVOn_FUNCTION 28), and the PWMs of ``GRIP_GRAB``,
    ``GRIP_RELEASE`` and ``GRIP_NEUTRAL`` (microseconds; ArduPilot's defaults).

    >>> s = GripperServo()
    >>> s.closed(1900), s.closed(1100), s.closed(1500), s.closed(0)
    (True, False, False, None)
    """

    output: int = 8
    grab_pwm: int = 1900
    release_pwm: int = 1100
    neutral_pwm: int = 1500

    def __post_init__(self) -> None:
        if not (isinstance(self.output, int) and 1 <= self.output <= 16):
            raise SiteError(f"the gripper servo output is 1..16, got {self.output!r}")
        for name in ("grab_pwm", "release_pwm", "neutral_pwm"):
            v = getattr(self, name)
            if not (isinstance(v, int) and 800 <= v <= 2200):
                raise SiteError(f"{name} must be a PWM in 800..2200 microseconds, got {v!r}")
        if self.grab_pwm == self.release_pwm:
            raise SiteError(f"the grab and release PWMs must differ, both are {self.grab_pwm}")

    def pwm_of(self, msg: Any) -> int:
        """The gripper output's PWM in a SERVO_OUTPUT_RAW (``port`` 0: outputs 1-16)."""
        return int(getattr(msg, f"servo{self.output}_raw"))

    def closed(self, pwm: int) -> bool | None:
        """Whether the gripper at ``pwm`` is closed; None for an unused output (0, 65535)."""
        if pwm <= 0 or pwm >= 65535:
            return None
        to_grab = abs(pwm - self.grab_pwm)
        return to_grab < abs(pwm - self.release_pwm) and to_grab < abs(pwm - self.neutral_pwm)


@dataclass(frozen=True, slots=True)
class SiteEvent:
    """One gripper move the site saw and what the model made of it (times: the site's clock)."""

    uav_id: int
    time_s: float
    closed: bool
    at: tuple[float, float, float]
    result: GripperResult


@dataclass(slots=True)
class _Watched:
    link: MavlinkLink
    ned: tuple[float, float, float] | None = None
    asked_s: float = -math.inf
    asked_ok: bool = False
    armed: bool = False


@dataclass
class _Serve:
    link: MavlinkLink


class SiteProcess:
    """The site process (module docstring) over ``work`` (the model), in the site frame about
    ``origin``, watching ``watch`` and serving on ``serve``. ``clock`` is the mission clock
    (scaled like the autopilots: ``Clock(speedup)``); ``gripper_offset_m`` how far below a
    vehicle's position its gripper point is. Use it as an async context manager, or
    :meth:`start` / :meth:`close`. :attr:`events` lists every gripper move decided.

    ``separation`` (a :class:`~skymason.planner.separation.Separation`): the site also watches
    the UAVs' protected volumes, from the firmware's own positions (GLOBAL_POSITION_INT at
    ``position_hz``, each sample held until the next), counting a UAV in the air while its
    HEARTBEAT says armed (a UAV hovering 0.2 m over a pick pad is in the air; one disarmed
    on the ground is not): :attr:`monitor` and the
    summary's ``separation_losses`` / ``min_separation_m``. An observer that is not the
    mission: its figures do not depend on what the mission believes."""

    def __init__(self, work: WorkSite, origin: GeoOrigin, watch: Sequence[str], serve: str, *,
                 clock: Clock | None = None, servo: GripperServo | None = None, system_id: int = SITE_SYSTEM_ID,
                 gripper_offset_m: float = 0.0, position_hz: float = 10.0, servo_hz: float = 10.0,
                 report_period_s: float = 0.5, reask_s: float = 10.0, separation: Separation | None = None,
                 ) -> None:
        if not watch:
            raise SiteError("a site process needs at least one link to watch the vehicles on (--watch)")
        if not (1 <= system_id <= 255):
            raise SiteError(f"the site's system id is 1..255, got {system_id}")
        for name, v in (("position_hz", position_hz), ("servo_hz", servo_hz), ("report_period_s", report_period_s),
                        ("reask_s", reask_s)):
            if not (math.isfinite(v) and v > 0):
                raise SiteError(f"{name} must be a positive number, got {v!r}")
        self.work = work
        self.origin = origin
        self.clock = clock if clock is not None else Clock()
        self.servo = servo or GripperServo()
        self.system_id = system_id
        self.gripper_offset_m = float(gripper_offset_m)
        self.position_hz, self.servo_hz = position_hz, servo_hz
        self.report_period_s, self.reask_s = report_period_s, reask_s
        self.watch_urls = list(watch)
        self.serve_url = serve
        self.events: list[SiteEvent] = []
        self.requests = 0
        """TUNNEL site requests answered."""
        self.sent: dict[str, int] = {"site_state": 0, "grasp": 0}
        """Messages served: TUNNEL site-state chunks, grasp reports."""
        self._watched: dict[int, _Watched] = {}
        self._watch_links: list[MavlinkLink] = []
        self._serve: _Serve | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self._site_version = -1
        self._payloads: list[tuple[int, bytes]] = []
        self.monitor: SeparationMonitor | None = None if separation is None else SeparationMonitor(separation)
        self._in_air: set[int] = set()
        self._armed_changed = asyncio.Event()

    # -- life -----------------------------------------------------------------------------------
    async def start(self) -> SiteProcess:
        """Open the links (a :class:`~skymason.vehicles.mavlink_link.LinkError` names one that
        cannot be) and start watching and serving."""
        try:
            for url in self.watch_urls:
                link = MavlinkLink(url, self.clock, source_system=self.system_id, source_component=M.MAV_COMP_ID_CAMERA)
                link.on_message = self._on_vehicle_message
                await link.open()
                self._watch_links.append(link)
            serve = MavlinkLink(self.serve_url, self.clock, source_system=self.system_id,
                                source_component=M.MAV_COMP_ID_CAMERA)
            serve.on_message = self._on_client_message
            await serve.open()
            self._serve = _Serve(serve)
        except BaseException:
            await self.close()
            raise
        self._tasks = [asyncio.ensure_future(self._ask_rates()), asyncio.ensure_future(self._report())]
        return self

    async def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks = []
        for link in self._watch_links:
            await link.close()
        self._watch_links = []
        if self._serve is not None:
            await self._serve.link.close()
            self._serve = None

    async def __aenter__(self) -> SiteProcess:
        return await self.start()

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    # -- watching -------------------------------------------------------------------------------
    def armed_uavs(self) -> list[int]:
        """The watched vehicles whose last HEARTBEAT said armed (in the air, or about to be)."""
        return sorted(k for k, w in self._watched.items() if w.armed)

    async def wait_all_disarmed(self, timeout_s: float) -> list[int]:
        """Wait up to ``timeout_s`` wall seconds until no watched vehicle's HEARTBEAT says
        armed (every one landed and disarmed); returns those still armed."""
        async def settle() -> None:
            while self.armed_uavs():
                self._armed_changed.clear()
                await self._armed_changed.wait()

        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(settle(), timeout_s)
        return self.armed_uavs()

    @property
    def vehicles(self) -> tuple[int, ...]:
        """The system ids of the vehicles watched (heard on a watch link), in order."""
        return tuple(sorted(self._watched))

    def _on_vehicle_message(self, s: SystemState, msg: Any) -> None:
        t = msg.get_type()
        sysid = s.system_id
        if sysid == self.system_id:
            return
        if t == "HEARTBEAT":
            w0 = self._watched.get(sysid)
            if w0 is not None:
                armed = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
                if armed != w0.armed:
                    w0.armed = armed
                    self._armed_changed.set()
            if msg.type != _GCS and sysid not in self._watched:
                link = next((lk for lk in self._watch_links if lk.systems.get(sysid) is s), None)
                if link is not None:
                    self._watched[sysid] = _Watched(link)
                    logger.info("site: watching UAV %d on %s", sysid, link.url)
            return
        w = self._watched.get(sysid)
        if w is None:
            return
        if t == "GLOBAL_POSITION_INT":
            if msg.lat == 0 and msg.lon == 0:
                return  # no position yet (ArduPilot before its first fix): not the site's null island
            lat, lon, alt = msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1e3
            if not (-90 <= lat <= 90 and -180 <= lon <= 180 and math.isfinite(alt)):
                raise SiteError(f"position out of range (lat {lat}, lon {lon})")
            n, e, d = global_to_ned(self.origin, lat, lon, alt)
            w.ned = (n, e, d)
            self._watch_separation(sysid, w.armed, Ned(n, e, d))
        elif t == "SERVO_OUTPUT_RAW":
            if int(msg.port) != 0:
                return  # outputs 17-32 (port 1): not the gripper's
            closed = self.servo.closed(self.servo.pwm_of(msg))
            if closed is None:
                return
            if w.ned is None:  # no position yet (before the GPS fix): only a first sighting open needs none
                if not closed and self.work.gripper_closed(sysid) is None:
                    self._observe(sysid, False, (math.nan, math.nan, math.nan))
                return
            self._observe(sysid, closed, w.ned)
        elif t == "COMMAND_ACK" and msg.command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            w.asked_ok = w.asked_ok or msg.result == M.MAV_RESULT_ACCEPTED

    def _watch_separation(self, uav: int, armed: bool, p: Ned) -> None:
        mon = self.monitor
        if mon is None:
            return
        now = self.clock.now()
        if armed:
            mon.place(uav, now, p)
            self._in_air.add(uav)
        elif uav in self._in_air:
            mon.remove(uav, now)
            self._in_air.discard(uav)
        mon.check_until(now)

    def _observe(self, uav: int, closed: bool, ned: tuple[float, float, float]) -> None:
        n, e, d = ned
        d += self.gripper_offset_m
        now = self.clock.now()
        known = self.work.gripper_closed(uav) is not None
        res = self.work.observe(uav, closed=closed, north_m=n, east_m=e, down_m=d, time_s=now)
        if res is None:
            if not known:
                self._send_grasp(uav)  # the first sighting: the sensor is there
            return
        self.events.append(SiteEvent(uav, now, closed, (n, e, d), res))
        where = f" (brick {res.brick_id})" if res.brick_id is not None else ""
        logger.info("site: UAV %d gripper %s at N %.2f E %.2f D %.2f: %s%s", uav, "closed" if closed else "opened",
                    n, e, d, res.outcome.text, where)
        self._send_grasp(uav)
        if res.outcome in (GripperOutcome.PLACED, GripperOutcome.DROPPED_ON_FILLED, GripperOutcome.DROPPED):
            self._send_site_state(None)

    async def _ask_rates(self) -> None:
        """GLOBAL_POSITION_INT and SERVO_OUTPUT_RAW from every vehicle watched, asked again
        every ``reask_s`` mission seconds (and every second until the first ACCEPTED)."""
        while True:
            now = self.clock.now()
            for sysid, w in list(self._watched.items()):
                if now - w.asked_s < (self.reask_s if w.asked_ok else 1.0):
                    continue
                w.asked_s = now
                for msg_id, hz in ((M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, self.position_hz),
                                   (M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, self.servo_hz)):
                    try:
                        w.link.send(w.link.mav.command_long_encode(sysid, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                                   msg_id, 1e6 / hz, 0, 0, 0, 0, 0), sysid)
                    except OSError as exc:
                        logger.warning("site: cannot ask UAV %d for telemetry: %s", sysid, exc)
            await self.clock.sleep(0.5)

    # -- serving --------------------------------------------------------------------------------
    def _on_client_message(self, s: SystemState, msg: Any) -> None:
        if msg.get_type() != "TUNNEL" or msg.payload_type != SITE_REQUEST_PAYLOAD_TYPE:
            return
        if msg.target_system not in (0, self.system_id):
            return
        self.requests += 1
        self._send_site_state(s.system_id)

    def _site_payloads(self) -> list[tuple[int, bytes]]:
        site = self.work.site
        if site.version != self._site_version:
            self._payloads = [(len(p), pad_payload(p)) for p in encode_site_state_from_flags(site.placed_flags())]
            self._site_version = site.version
        return self._payloads

    def _send_site_state(self, to: int | None) -> None:
        sv = self._serve
        if sv is None:
            return
        link = sv.link
        for length, padded in self._site_payloads():
            try:
                link.send(link.mav.tunnel_encode(to or 0, 0, SITE_STATE_PAYLOAD_TYPE, length, padded), to)
            except OSError as exc:
                logger.warning("site: cannot send the site state: %s", exc)
                return
            self.sent["site_state"] += 1

    def _send_grasp(self, uav: int) -> None:
        sv = self._serve
        closed = self.work.gripper_closed(uav)
        if sv is None or closed is None:
            return
        link = sv.link
        value = encode_site_grasp(self.work.holding(uav), closed)
        boot_ms = int(self.clock.now() * 1000) & 0xFFFFFFFF
        try:
            link.send(link.mav.named_value_int_encode(boot_ms, site_grasp_name(uav).encode(), value))
        except OSError as exc:
            logger.warning("site: cannot send UAV %d's grasp report: %s", uav, exc)
            return
        self.sent["grasp"] += 1

    async def _report(self) -> None:
        """The periodic reports: the site state and every known grasp sensor, every
        ``report_period_s`` mission seconds (at most 5 a wall second)."""
        while True:
            self._send_site_state(None)
            for uav in self.work.vehicles:
                self._send_grasp(uav)
            await self.clock.sleep(max(self.report_period_s, 0.2 * self.clock.speedup))

    def summary(self) -> dict[str, Any]:
        """What the site saw (JSON-ready): bricks placed and dropped, the gripper moves decided
        by outcome, the requests served, the vehicles watched."""
        by: dict[str, int] = {}
        for ev in self.events:
            by[ev.result.outcome.name] = by.get(ev.result.outcome.name, 0) + 1
        site = self.work.site
        out: dict[str, Any] = {"bricks": len(site), "placed": len(site.placed_brick_ids()), "dropped": site.dropped_bricks,
                               "outcomes": by, "vehicles": list(self.vehicles),
                               "requests": self.requests, "sent": dict(self.sent)}
        if self.monitor is not None:
            closest = self.monitor.min_distance_m
            out["separation_losses"] = len(self.monitor.all_losses)
            out["min_separation_m"] = None if math.isinf(closest) else round(closest, 3)
        return out

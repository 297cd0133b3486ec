"""A mission's link to a site process: the site observation and the grasp sensors from the site.

A site process (:mod:`skymason.worksite.process`, ``skymason site``) decides grasps and
releases by watching the vehicles, and serves from its own system id
(:data:`~skymason.vehicles.site_protocol.SITE_SYSTEM_ID`) the TUNNEL site protocol and one
grasp sensor per UAV (NAMED_VALUE_INT ``GRASP<k>``, :func:`~skymason.vehicles.site_protocol.decode_site_grasp`).
:class:`SiteLink` is the mission's end of that: one pymavlink :class:`~skymason.vehicles.mavlink_link.MavlinkLink`
(normally ``udpin:127.0.0.1:PORT``, the site sending there with ``--serve udpout:127.0.0.1:PORT``),
whatever backend flies the vehicles (pymavlink or MAVSDK), giving each vehicle

- a :class:`~skymason.vehicles.site_source.SiteSource` (:meth:`SiteLink.site_source`): the
  TUNNEL site protocol to the site's system id. Each vehicle's source has its own inbox, so
  robots observing at once do not take each other's answers. A silent site is
  :class:`~skymason.vehicles.site_source.SiteUnobservable`, never a lost vehicle;
- a grasp sensor (:meth:`SiteLink.grasp_sensor`, a :class:`SiteGraspSensor`): the adapters
  (:class:`~skymason.vehicles.mavlink_actions.MavlinkActions`) take the first report that
  arrived after the gripper command was sent *and* shows the gripper in the commanded state
  (closed after a grab, open after a release): the site saw the servo move, and decided.

``fly(..., site="udpin:127.0.0.1:PORT")`` (``skymason run --site URL``) opens one and plugs it
into every vehicle.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import Any

from skymason.vehicles.base import VehicleError
from skymason.vehicles.clock import Clock
from skymason.vehicles.mavlink_link import MavlinkLink, SystemState
from skymason.vehicles.site_protocol import (SITE_SYSTEM_ID, SITE_STATE_PAYLOAD_TYPE, SiteProtocolError,
                                             decode_site_grasp, pad_payload)
from skymason.vehicles.site_source import SiteSource, TunnelSiteSource

__all__ = ["SiteLink", "SiteGraspSensor", "SITE_LINK_SYSTEM_ID"]

logger = logging.getLogger(__name__)

SITE_LINK_SYSTEM_ID = 254
"""The system id a mission's site link sends as (not the vehicles' ground station's 255, whose
address binding on the site's side is the vehicles' own business)."""


class _Transport:
    """The :class:`~skymason.vehicles.site_source.TunnelTransport` of one vehicle's site source."""

    def __init__(self, link: SiteLink, uav_id: int) -> None:
        self.site = link
        self.uav_id = uav_id
        self.inbox: list[Any] = []
        self.ack_timeout_s = link.ack_timeout_s
        self.link_timeout_s = link.link_timeout_s

    async def send_tunnel(self, payload_type: int, payload: bytes) -> None:
        link = self.site.link
        link.send(link.mav.tunnel_encode(self.site.system_id, 0, payload_type, len(payload), pad_payload(payload)),
                  self.site.system_id)

    def take_tunnel(self) -> list[Any]:
        self.site._pump()
        got, self.inbox = self.inbox, []
        return got

    async def wait_until(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
        if not await self.site.link.wait_for(self.site.system_id, lambda s: predicate(), timeout_s):
            raise VehicleError(self.uav_id, f"timed out after {timeout_s:g} s waiting for {what} from the site "
                                            f"process on {self.site.url}")


class SiteGraspSensor:
    """UAV ``uav_id``'s grasp sensor at the site (module docstring)."""

    name = "site grasp sensor"

    def __init__(self, link: SiteLink, uav_id: int) -> None:
        self.site = link
        self.uav_id = uav_id

    def mark(self) -> int:
        """The count of site messages so far: reports after it are fresh."""
        return self.site._state.arrivals

    def report(self) -> tuple[bool, bool, int] | None:
        """``(held, closed, arrival no.)`` of the latest report, None if none came."""
        return self.site._grasp.get(self.uav_id)

    async def wait(self, timeout_s: float, *, after: int = -1, closed: bool | None = None) -> tuple[bool, bool, int] | None:
        """The latest report that arrived after message ``after`` and, if ``closed`` is given,
        shows the gripper so; None after ``timeout_s`` mission seconds without one."""
        def ok(_: SystemState) -> bool:
            r = self.report()
            return r is not None and r[2] > after and (closed is None or r[1] == closed)

        if await self.site.link.wait_for(self.site.system_id, ok, timeout_s):
            return self.report()
        return None


class SiteLink:
    """The mission's link to the site process at ``url`` (module docstring); ``site_bricks``
    the structure's brick ids in slot order; ``system_id`` the site's. Timeouts (mission
    seconds of ``clock``) are the vehicles' (``ack_timeout_s``, ``link_timeout_s``: a site source
    asks for the state ``ack_timeout_s`` at a time, for ``link_timeout_s`` at least)."""

    def __init__(self, url: str, clock: Clock, *, site_bricks: Sequence[int], system_id: int = SITE_SYSTEM_ID,
                 ack_timeout_s: float = 1.5, link_timeout_s: float = 3.0) -> None:
        self.url = url
        self.clock = clock
        self.site_bricks = tuple(site_bricks)
        self.system_id = system_id
        self.ack_timeout_s = ack_timeout_s
        self.link_timeout_s = link_timeout_s
        self.link = MavlinkLink(url, clock, source_system=SITE_LINK_SYSTEM_ID)
        self.link.on_message = self._on_message
        self._state = self.link.system(system_id)
        self._inboxes: list[_Transport] = []
        self._grasp: dict[int, tuple[bool, bool, int]] = {}
        self.refused = 0

    async def open(self) -> SiteLink:
        await self.link.open()
        return self

    async def close(self) -> None:
        await self.link.close()

    async def __aenter__(self) -> SiteLink:
        return await self.open()

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    def _on_message(self, s: SystemState, msg: Any) -> None:
        if s.system_id != self.system_id or msg.get_type() != "NAMED_VALUE_INT":
            return
        name = str(msg.name).rstrip("\x00")
        try:
            got = decode_site_grasp(name, int(msg.value))
        except SiteProtocolError as exc:
            self.refused += 1
            logger.warning("%s: site grasp report refused: %s", self.url, exc)
            return
        if got is not None:
            uav, held, closed = got
            self._grasp[uav] = (held, closed, s.arrivals)

    def _pump(self) -> None:
        """The site's TUNNEL messages, into every vehicle's inbox."""
        got = [m for m in self._state.tunnel if m.payload_type == SITE_STATE_PAYLOAD_TYPE]
        self._state.tunnel.clear()
        if got:
            for t in self._inboxes:
                t.inbox.extend(got)
                del t.inbox[:-64]

    def site_source(self, uav_id: int) -> SiteSource:
        """UAV ``uav_id``'s view of the construction: the site's TUNNEL site protocol."""
        t = _Transport(self, uav_id)
        self._inboxes.append(t)
        src = TunnelSiteSource(t, self.site_bricks)
        src.name = f"site process on {self.url} (TUNNEL site protocol, system id {self.system_id})"
        return src

    def grasp_sensor(self, uav_id: int) -> SiteGraspSensor:
        """UAV ``uav_id``'s grasp sensor at the site."""
        return SiteGraspSensor(self, uav_id)

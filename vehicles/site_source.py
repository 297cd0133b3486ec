"""Where a robot sees the construction from: the site observation, as a pluggable source.

The communication-less strategy (paper section V, Alg. 3) has robots that only *observe* the
wall: which bricks are placed. How a real team observes it is theirs to choose (a camera on
each UAV, a motion-capture system, a construction-state service on the companion computer),
so the observation sits behind one small interface, :class:`SiteSource`, and each
:class:`~skymason.vehicles.base.Vehicle` holds one (``vehicle.site_source``, used by
:meth:`~skymason.vehicles.base.Vehicle.observe_site`):

- :class:`TunnelSiteSource`: the TUNNEL site protocol of :mod:`skymason.vehicles.site_protocol` over the
  vehicle's own MAVLink link (skymason's mock autopilot answers it; a companion computer can).
  Both MAVLink adapters give every vehicle one by default.
- :class:`CallbackSiteSource`: any function of yours (plain or async) that returns the placed
  brick ids, e.g. a vision node's latest estimate.
- :class:`NoSiteSource`: nothing observes the site; :meth:`observe` raises
  :class:`SiteUnobservable` naming what is missing. The mission checks the sources before
  take-off work starts (``skymason.mission.mavlink_backend``), so a missing one is a set-up error.
"""

from __future__ import annotations

import abc
import inspect
from collections.abc import Awaitable, Callable, Iterable, Sequence
from typing import Any, Protocol

from skymason.vehicles.errors import VehicleError, VehicleLost
from skymason.vehicles.site_protocol import SITE_REQUEST_PAYLOAD_TYPE, SITE_STATE_PAYLOAD_TYPE, SiteStateAssembler

__all__ = ["SiteSource", "SiteUnobservable", "TunnelSiteSource", "TunnelTransport", "CallbackSiteSource", "NoSiteSource"]


class SiteUnobservable(VehicleError):
    """A robot has no way to observe the construction (no source, or it gave no answer)."""


class SiteSource(abc.ABC):
    """One robot's view of the construction. ``name`` says what it is in messages."""

    name: str = "site source"

    @abc.abstractmethod
    async def observe(self) -> frozenset[int]:
        """The ids of the bricks seen placed. Raises :class:`SiteUnobservable` if there is no
        answer, :class:`~skymason.vehicles.base.VehicleLost` if the vehicle carrying it is lost."""


class NoSiteSource(SiteSource):
    """No observation at all: :meth:`observe` says so, for UAV ``uav_id``, with ``why``."""

    name = "no site source"

    def __init__(self, uav_id: int, why: str = "no site observation source is configured") -> None:
        self.uav_id = uav_id
        self.why = why

    async def observe(self) -> frozenset[int]:
        raise SiteUnobservable(self.uav_id, self.why)


class CallbackSiteSource(SiteSource):
    """A source of your own: ``fn()`` (plain or async) returns the placed brick ids.

    >>> import asyncio
    >>> asyncio.run(CallbackSiteSource(lambda: [3, 1], uav_id=1).observe()) == {1, 3}
    True
    """

    def __init__(self, fn: Callable[[], Iterable[int] | Awaitable[Iterable[int]]], *, uav_id: int = 0,
                 name: str = "callback site source") -> None:
        self.fn = fn
        self.uav_id = uav_id
        self.name = name

    async def observe(self) -> frozenset[int]:
        try:
            got: Any = self.fn()
            if inspect.isawaitable(got):
                got = await got
            return frozenset(int(b) for b in got)
        except VehicleError:
            raise
        except Exception as exc:  # a user's source failing is a refusal with its words, not a traceback
            raise SiteUnobservable(self.uav_id, f"{self.name} failed: {exc}") from None


class TunnelTransport(Protocol):
    """What :class:`TunnelSiteSource` needs of a MAVLink adapter."""

    uav_id: int
    ack_timeout_s: float
    link_timeout_s: float

    async def send_tunnel(self, payload_type: int, payload: bytes) -> None:
        """Send one TUNNEL message to the vehicle."""

    def take_tunnel(self) -> list[Any]:
        """The TUNNEL messages received from the vehicle since the last call (payload_type,
        payload_length, payload), and forget them."""

    async def wait_until(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
        """Wait for ``predicate``; VehicleLost on silence, VehicleError on time-out."""


class TunnelSiteSource(SiteSource):
    """The TUNNEL site protocol (:mod:`skymason.vehicles.site_protocol`) over a vehicle's link: a
    request, then the site state in as many TUNNEL messages as the slots need; asked
    ``attempts`` times, ``transport.ack_timeout_s`` each, and for at least the transport's
    ``link_timeout_s`` (a vehicle silent that long is reported lost by ``wait_until``, not
    "unobservable": a link outage is not a missing site camera), before :class:`SiteUnobservable`."""

    name = "TUNNEL site protocol"

    def __init__(self, transport: TunnelTransport, site_bricks: Sequence[int], *, attempts: int = 5) -> None:
        self.transport = transport
        self.site_bricks = tuple(site_bricks)
        self.attempts = attempts

    async def observe(self) -> frozenset[int]:
        t = self.transport
        if not self.site_bricks:
            raise SiteUnobservable(t.uav_id, "the TUNNEL site protocol needs the structure's brick ids (site_bricks)")
        asm = SiteStateAssembler(self.site_bricks)

        def got() -> bool:
            for m in t.take_tunnel():
                if m.payload_type == SITE_STATE_PAYLOAD_TYPE:
                    asm.feed(m)
            return asm.complete

        asked, waited_s = 0, 0.0
        while asked < self.attempts or waited_s <= t.link_timeout_s:
            asked += 1
            waited_s += t.ack_timeout_s
            t.take_tunnel()  # answers to an earlier request are stale
            await t.send_tunnel(SITE_REQUEST_PAYLOAD_TYPE, b"")
            try:
                await t.wait_until(got, t.ack_timeout_s, "the site state")
                return asm.placed_ids
            except VehicleLost:
                raise
            except VehicleError:
                continue
        raise SiteUnobservable(t.uav_id, f"no site state after {asked} TUNNEL requests: nothing on the "
                                         "vehicle's link answers the site protocol")

"""A fleet of mock vehicles on loopback UDP, as an async context manager.

>>> async def demo():                                     # doctest: +SKIP
...     async with MockFleet(n=3, speedup=10, fail_prob=0.25, seed=1) as fleet:
...         url = fleet.connection_strings[0]             # 'udpin:127.0.0.1:PORT' (pymavlink)
...         murl = fleet.mavsdk_connection_strings[0]     # 'udpin://127.0.0.1:PORT' (MAVSDK 4)
...         fleet.crash(2); fleet.outage(3, duration_s=5.0)

Layout: UAV ``k`` (1..n) is MAVLink system ``k``, component 1. Its socket is bound to
``host:vehicle_port`` (``bind_port_base + k - 1``, or a free port when ``bind_port_base`` is 0,
the default) and it sends to ``host:client_port``: ``client_port_base + k - 1`` (PX4 SITL uses
14540 + k - 1), or free ports chosen for you when ``client_port_base`` is ``None`` (the default,
for tests). The client *listens* there (pymavlink ``udpin:``, MAVSDK ``udpin://``) and sends
from there; the vehicle answers only that address (and its ground-station link's), whoever
else sends to it. ``client_link="udpout"`` configures no client port: the client connects to
the vehicle's port (pymavlink ``udpout:``, MAVSDK ``udpout://``, :attr:`MockFleet.connection_strings`
say so), and the vehicle answers the first sender of a valid MAVLink packet, for good.

Signing and privileges: ``signing_key`` (32 bytes, 64 hex digits or a passphrase; never in a
``repr``) turns MAVLink 2 signing on for every vehicle: all they send is signed, and they
hear only validly signed packets (:meth:`MockFleet.signing_stats` counts the rest).
INJECT_FAILURE is then taken from signed packets; without signing it is DENIED unless
``allow_fault_injection=True``. Parameter writes come from signed packets, or without signing
from the configured link addresses only.

With ``shared_port=True`` every vehicle sends to the one client port ``client_ports[0]`` and the
fleet behaves like one MAVLink bus: a datagram reaching any vehicle socket is given to all
vehicles (each keeps what is addressed to it), so a client that replies to just one of the
source addresses (pymavlink's ``udpin``) still reaches every vehicle.

Spawn: UAV ``k`` boots on the ground at local NED ``SpawnLayout.position(k)`` = ``(north_m,
east_m + spacing_m * (k - 1), 0)``, by default a line eastwards from the site origin, 3 m
apart. ``home`` is the site origin (the frame of the site and of GPS_GLOBAL_ORIGIN); each
vehicle's HOME_POSITION is where it booted, its spawn point, as on real vehicles: homes are
metres apart, and a mission must fly in the site frame (``--origin`` = :attr:`MockFleet.site_origin`)
to find the stock and the wall. ``home_at_spawn=False`` puts every HOME_POSITION at the origin.

A vehicle that dies ends the fleet: an exception that escapes one of its callbacks (its tick
timer, its datagrams; the timer chain would end there and the vehicle fall silent for good),
or a tick that raises :data:`DEAD_AFTER_TICK_ERRORS` times in a row (one bad tick is counted
and carried on from, see :mod:`skymason.mock_autopilot.udp`). The fleet then closes every
vehicle, and :attr:`MockFleet.failure` (a :class:`VehicleDied`) names the vehicle and the
exception; :meth:`MockFleet.wait_failure` returns it. The command line exits 1 with it.
"""

from __future__ import annotations

import asyncio
import logging
import math
import sys
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from skymason.mock_autopilot.errors import ConfigError, MockAutopilotError
from skymason.planner.separation import DEFAULT_SEPARATION, Separation, SeparationLoss, SeparationMonitor
from skymason.vehicles.geo import DEFAULT_HOME, GeoOrigin
from skymason.mock_autopilot.gripper import GripperTolerances
from skymason.mock_autopilot.site import Site
from skymason.mock_autopilot.udp import SimClock, VehicleEndpoint, free_udp_ports
from skymason.mock_autopilot.vehicle import PROFILES, MockVehicle, VehicleConfig

__all__ = ["MockFleet", "SpawnLayout", "VehicleDied", "DEFAULT_CLIENT_PORT_BASE", "DEFAULT_VEHICLE_PORT_BASE",
           "DEAD_AFTER_TICK_ERRORS"]

logger = logging.getLogger(__name__)

DEFAULT_CLIENT_PORT_BASE = 14540
"""Where PX4 SITL instance k sends: 14540 + k - 1 (the CLI default)."""
DEFAULT_VEHICLE_PORT_BASE = 18570
"""Where PX4 SITL instance k listens: 18570 + k - 1 (the CLI default)."""
DEAD_AFTER_TICK_ERRORS = 5
"""Ticks in a row that raised after which a vehicle is dead (its telemetry has stopped)."""


class VehicleDied(MockAutopilotError):
    """UAV ``uav`` (1-based; MAVLink ``system_id``) of a fleet died of ``exception`` (see the
    module docstring); the fleet's other vehicles were stopped. Its message is one line."""

    def __init__(self, uav: int, system_id: int, exception: BaseException) -> None:
        self.uav, self.system_id, self.exception = uav, system_id, exception
        what = " ".join(str(exception).split())
        what = f"{type(exception).__name__}: {what[:200]}" if what else type(exception).__name__
        super().__init__(f"UAV {uav} (system id {system_id}) died of {what}; the other vehicles were stopped")


class _WatchedEndpoint(VehicleEndpoint):
    """A :class:`VehicleEndpoint` whose death (see the module docstring) is told to ``on_death``
    once, after the endpoint closed itself."""

    def __init__(self, *args: Any, on_death: Callable[[_WatchedEndpoint, BaseException], None], **kw: Any) -> None:
        super().__init__(*args, **kw)
        self._on_death = on_death
        self._failing_ticks = 0  # ticks in a row that raised
        self.dead = False

    def die(self, exc: BaseException) -> None:
        if self.dead:
            return
        self.dead = True
        self.close()
        self._on_death(self, exc)

    def _failed(self, what: str) -> None:  # called from the except clause of a failed tick, receive...
        super()._failed(what)
        if what == "tick":
            self._failing_ticks += 1
            if self._failing_ticks >= DEAD_AFTER_TICK_ERRORS:
                exc = sys.exc_info()[1]
                self.die(exc if exc is not None else RuntimeError(f"{DEAD_AFTER_TICK_ERRORS} ticks in a row failed"))

    def _on_timer(self) -> None:
        before = self.tick_errors
        try:
            super()._on_timer()
        except Exception as exc:  # escaped: the timer chain ends here
            self.die(exc)
            return
        if self.tick_errors == before:
            self._failing_ticks = 0

    def _received(self, data: bytes, addr: tuple[Any, ...]) -> None:
        try:
            super()._received(data, addr)
        except Exception as exc:
            self.die(exc)

    def _received_gcs(self, data: bytes, addr: tuple[Any, ...]) -> None:
        try:
            super()._received_gcs(data, addr)
        except Exception as exc:
            self.die(exc)

    def poke(self) -> None:
        try:
            super().poke()
        except Exception as exc:
            self.die(exc)


@dataclass(frozen=True, slots=True)
class SpawnLayout:
    """Spawn points: UAV k on the ground at ``(north_m, east_m + spacing_m * (k - 1), 0)``
    (local NED metres), or at ``points[k - 1]`` when ``points`` are given (:meth:`at`)."""

    north_m: float = 0.0
    east_m: float = 0.0
    spacing_m: float = 3.0
    points: tuple[tuple[float, float, float], ...] = ()

    def position(self, k: int) -> tuple[float, float, float]:
        if self.points:
            if not 1 <= k <= len(self.points):
                raise ConfigError(f"no spawn point for UAV {k}: the layout has {len(self.points)}")
            return self.points[k - 1]
        return (self.north_m, self.east_m + self.spacing_m * (k - 1), 0.0)

    @classmethod
    def at(cls, points: Iterable[tuple[float, float, float]]) -> SpawnLayout:
        """UAV k at ``points[k - 1]`` (e.g. a deconflicted mission's spawns, one behind each pad)."""
        pts = tuple((float(n), float(e), float(d)) for n, e, d in points)
        if not all(math.isfinite(v) for p in pts for v in p):
            raise ConfigError(f"spawn points must be finite, got {pts!r}")
        return cls(points=pts)

    @classmethod
    def behind_stock(cls, stock: tuple[float, float, float], n: int, *, back_m: float = 3.0, spacing_m: float = 2.0) -> SpawnLayout:
        """A line ``back_m`` south of the stock, centred on it, ``spacing_m`` apart.

        Same rule as ``skymason.mission.runner.spawn_point``: UAV k at
        ``(stock_n - back_m, stock_e + spacing_m * (k - (n + 1) / 2))``.
        """
        return cls(stock[0] - back_m, stock[1] - spacing_m * (n - 1) / 2.0, spacing_m)


class MockFleet:
    """``n`` mock vehicles sharing one :class:`Site`, one sim clock and one site origin.

    Times are sim seconds (``speedup`` sim seconds per wall second). ``crashes`` maps UAV k to
    the sim time of its crash, ``outages`` lists ``(k, start_s, duration_s)``. ``packet_loss_pct``
    applies to each link in both directions. ``vehicle_options`` are passed on to every
    :class:`~skymason.mock_autopilot.vehicle.VehicleConfig`.
    """

    def __init__(
        self,
        n: int = 1,
        *,
        site: Site | None = None,
        autopilot: str = "px4",
        speedup: float = 1.0,
        fail_prob: float = 0.0,
        packet_loss_pct: float = 0.0,
        seed: int = 0,
        shared_port: bool = False,
        host: str = "127.0.0.1",
        client_port_base: int | None = None,
        bind_port_base: int = 0,
        home: GeoOrigin | tuple[float, float, float] = DEFAULT_HOME,
        spawn: SpawnLayout = SpawnLayout(),
        horizontal_speed_m_s: float = 2.0,
        climb_rate_m_s: float = 1.0,
        descent_rate_m_s: float = 1.0,
        gripper: GripperTolerances | None = None,
        crashes: Mapping[int, float] | None = None,
        outages: Iterable[tuple[int, float, float]] = (),
        max_wall_rate_hz: float = 50.0,
        profile: str = "default",
        gcs_port: int | None = None,
        first_sysid: int = 1,
        client_link: str = "udpin",
        signing_key: bytes | str | None = None,
        allow_fault_injection: bool = False,
        separation: Separation | None = DEFAULT_SEPARATION,
        collision_radius_m: float | None = None,
        **vehicle_options: Any,
    ):
        if not (isinstance(n, int) and 1 <= n <= 250):
            raise ConfigError(f"a fleet has 1..250 vehicles, got {n!r}")
        if not (math.isfinite(speedup) and speedup > 0):
            raise ConfigError(f"speedup must be a positive number, got {speedup!r}")
        for port_base, what in ((client_port_base, "client port base"), (bind_port_base, "vehicle port base")):
            if port_base is not None and not (0 <= port_base and port_base + n - 1 <= 65535):
                raise ConfigError(f"{what} {port_base} leaves no room for {n} ports below 65536")
        if profile not in PROFILES:
            raise ConfigError(f"unknown mock profile {profile!r}; known: {', '.join(PROFILES)}")
        vehicle_options = {**PROFILES[profile], **vehicle_options}
        self.profile = profile
        if not (isinstance(first_sysid, int) and 1 <= first_sysid and first_sysid + n - 1 <= 250):
            raise ConfigError(f"system ids {first_sysid}..{first_sysid + n - 1} do not fit in 1..250")
        if gcs_port is not None and not (1 <= gcs_port <= 65535):
            raise ConfigError(f"ground-station port must be in 1..65535, got {gcs_port}")
        self.gcs_port = gcs_port
        if client_link not in ("udpin", "udpout"):
            raise ConfigError(f"client_link must be 'udpin' (the vehicle sends to a listening client) or 'udpout' "
                              f"(the client connects to the vehicle), got {client_link!r}")
        if client_link == "udpout" and shared_port:
            raise ConfigError("a shared-port fleet sends to one client port: it needs client_link='udpin'")
        self.client_link = client_link
        self.first_sysid = first_sysid
        # the mock watches its vehicles' protected volumes, as an outside observer: what the
        # mission believes does not enter into it
        self.airspace = (SeparationMonitor(separation, on_loss=self._on_loss_start, on_closer=self._on_separation_loss)
                         if separation else None)
        self.on_separation_loss: Callable[[SeparationLoss], None] | None = None
        """Called when a separation loss starts (system ids; ``end_s`` still ``inf``), e.g. to print it."""
        if collision_radius_m is not None and not (math.isfinite(collision_radius_m) and collision_radius_m > 0):
            raise ConfigError(f"collision radius must be a positive number of metres, got {collision_radius_m!r}")
        self.collision_radius_m = collision_radius_m
        self.collisions: list[tuple[int, int, float]] = []  # (uav a, uav b, sim time): both crashed
        self.n = n
        self.site = site if site is not None else Site([], (0.0, 0.0, 0.0))
        self.speedup = float(speedup)
        self.shared_port = shared_port
        self.host = host
        self._client_port_base = client_port_base
        self._bind_port_base = bind_port_base
        crashes = dict(crashes or {})
        outage_map: dict[int, list[tuple[float, float]]] = {}
        for k, start, dur in outages:
            outage_map.setdefault(int(k), []).append((float(start), float(dur)))
        for k in list(crashes) + list(outage_map):
            if not 1 <= k <= n:
                raise ConfigError(f"fault for UAV {k}, but the fleet has UAVs 1..{n}")
        self.configs = [
            VehicleConfig(
                system_id=first_sysid + k - 1, autopilot=autopilot, spawn=spawn.position(k), home=GeoOrigin(*home),
                horizontal_speed_m_s=horizontal_speed_m_s, climb_rate_m_s=climb_rate_m_s, descent_rate_m_s=descent_rate_m_s,
                fail_prob=fail_prob, packet_loss_pct=packet_loss_pct, seed=seed, speedup=speedup,
                max_wall_rate_hz=max_wall_rate_hz, gripper=gripper or GripperTolerances(),
                crash_at_s=crashes.get(k), outages=tuple(outage_map.get(k, ())), signing_key=signing_key,
                allow_fault_injection=allow_fault_injection, **vehicle_options,
            )
            for k in range(1, n + 1)
        ]
        self.vehicles: list[MockVehicle] = []
        self.endpoints: list[VehicleEndpoint] = []
        self.client_ports: list[int] = []
        self.clock: SimClock | None = None
        self._recent: dict[tuple[tuple[Any, ...], bytes], None] = {}  # shared-port bus: recently delivered packets
        self.failure: VehicleDied | None = None
        """The first vehicle that died (see the module docstring), or ``None``."""
        self._failed = asyncio.Event()

    # -- lifecycle ----------------------------------------------------------------------
    async def start(self) -> MockFleet:
        """Bind the sockets and start the vehicles (sim time 0 is now)."""
        if self.clock is not None:
            return self
        self.clock = SimClock(self.speedup)
        n = self.n
        if self.client_link == "udpout":
            ports = []
        elif self._client_port_base is None:
            ports = free_udp_ports(1 if self.shared_port else n, self.host)
        else:
            ports = [self._client_port_base] if self.shared_port else [self._client_port_base + i for i in range(n)]
        self.client_ports = [ports[0]] * n if self.shared_port else ports
        bus = self._bus if self.shared_port else None
        try:
            for k, cfg in enumerate(self.configs, start=1):
                v = MockVehicle(cfg, self.site, now_s=0.0)
                bind_port = self._bind_port_base + k - 1 if self._bind_port_base else 0
                gcs = ((self.host, 0), (self.host, self.gcs_port)) if self.gcs_port is not None else None
                remote = (self.host, self.client_ports[k - 1]) if self.client_ports else None
                ep = _WatchedEndpoint(v, self.clock, bind=(self.host, bind_port), remote=remote, on_datagram=bus, gcs=gcs,
                                      on_death=self._vehicle_died)
                v.airspace = self.airspace
                self.vehicles.append(v)
                self.endpoints.append(ep)
                await ep.start()
        except BaseException:
            self.close()
            raise
        return self

    def _bus(self, _ep: VehicleEndpoint, data: bytes, addr: tuple[Any, ...]) -> None:
        # A client that sends each packet to every vehicle address it has heard from (MAVSDK
        # does) would otherwise have the bus deliver it N times. MAVLink sequence numbers make
        # two distinct packets differ, so identical bytes from the same sender seen recently
        # are one packet arriving on several sockets.
        key = (addr, data)
        if key in self._recent:
            return
        self._recent[key] = None
        if len(self._recent) > 4 * self.n + 16:
            self._recent.pop(next(iter(self._recent)))
        for ep in self.endpoints:
            try:
                ep.feed(data, addr)
            except Exception as exc:  # that vehicle's death, not the sender's socket's
                if isinstance(ep, _WatchedEndpoint):
                    ep.die(exc)
                else:
                    raise

    def _vehicle_died(self, ep: VehicleEndpoint, exc: BaseException) -> None:
        if self.failure is None:
            k = self.endpoints.index(ep) + 1
            self.failure = VehicleDied(k, ep.vehicle.system_id, exc)
            logger.error("mock fleet: %s", self.failure, extra={"vehicle_died": True})
            self._failed.set()
        self.close()

    async def wait_failure(self) -> VehicleDied:
        """Wait until a vehicle dies (see the module docstring); returns :attr:`failure`."""
        await self._failed.wait()
        assert self.failure is not None
        return self.failure

    def close(self) -> None:
        """Close every socket (idempotent)."""
        for ep in self.endpoints:
            ep.close()

    async def __aenter__(self) -> MockFleet:
        return await self.start()

    async def __aexit__(self, *exc: object) -> None:
        self.close()
        await asyncio.sleep(0)

    # -- addresses ----------------------------------------------------------------------
    @property
    def site_origin(self) -> GeoOrigin:
        """The site's geodetic origin: give it to the mission (``--origin``, ``fly(origin=)``)."""
        return self.configs[0].home

    @property
    def connection_strings(self) -> list[str]:
        """pymavlink connection strings, one per UAV: ``udpin:HOST:CLIENT_PORT`` (the client
        listens), or with ``client_link="udpout"`` ``udpout:HOST:VEHICLE_PORT``."""
        if self.client_link == "udpout":
            return [f"udpout:{h}:{p}" for h, p in self.vehicle_addresses]
        return [f"udpin:{self.host}:{p}" for p in self.client_ports]

    @property
    def mavsdk_connection_strings(self) -> list[str]:
        """MAVSDK 4 connection URLs, one per UAV: ``udpin://HOST:CLIENT_PORT`` (``udpout://HOST:VEHICLE_PORT``)."""
        if self.client_link == "udpout":
            return [f"udpout://{h}:{p}" for h, p in self.vehicle_addresses]
        return [f"udpin://{self.host}:{p}" for p in self.client_ports]

    @property
    def signing(self) -> bool:
        """True if the vehicles sign and verify MAVLink 2 packets (``signing_key``)."""
        return self.configs[0].signing_key is not None

    def signing_stats(self, k: int | None = None) -> dict[str, int]:
        """UAV ``k``'s signature verdicts (:attr:`MockVehicle.signing_stats`: ``ok``, ``unsigned``,
        ``bad_signature``, ``replayed``, ``stale``), or the fleet's sums when ``k`` is None."""
        if k is not None:
            return self.vehicle(k).signing_stats
        total: dict[str, int] = {}
        for v in self.vehicles:
            for name, c in v.signing_stats.items():
                total[name] = total.get(name, 0) + c
        return total

    def refused(self, k: int | None = None) -> dict[str, int]:
        """Privileged requests refused for their source (``INJECT_FAILURE``, ``PARAM_SET``), per UAV or summed."""
        vs = [self.vehicle(k)] if k is not None else self.vehicles
        total: dict[str, int] = {}
        for v in vs:
            for name, c in v.refused.items():
                total[name] = total.get(name, 0) + c
        return total

    @property
    def gcs_addresses(self) -> list[tuple[str, int] | None]:
        """Each vehicle's ground-station link socket ``(host, port)`` (``None`` without ``gcs_port``)."""
        return [ep.gcs_address for ep in self.endpoints]

    @property
    def vehicle_addresses(self) -> list[tuple[str, int]]:
        """``(host, port)`` each vehicle's socket is bound to (for ``udpout:`` clients)."""
        return [ep.local_address for ep in self.endpoints]

    # -- access and faults --------------------------------------------------------------
    def vehicle(self, k: int) -> MockVehicle:
        """UAV ``k`` (1-based; its system id is ``first_sysid + k - 1``, k by default)."""
        if not 1 <= k <= len(self.vehicles):
            raise ConfigError(f"no UAV {k}: the fleet has UAVs 1..{len(self.vehicles)}")
        return self.vehicles[k - 1]

    def now_s(self) -> float:
        """Current sim time, seconds."""
        if self.clock is None:
            raise ConfigError("the fleet is not started")
        return self.clock.now()

    @property
    def separation_losses(self) -> list[SeparationLoss]:
        """Every separation loss seen so far (:class:`skymason.planner.separation.SeparationLoss`,
        system ids), the open ones included."""
        if self.airspace is None:
            return []
        return self.airspace.all_losses

    @property
    def min_separation_m(self) -> float:
        """The closest two vehicles came horizontally at one height (``inf``: never)."""
        return math.inf if self.airspace is None else self.airspace.min_distance_m

    def summary(self) -> dict[str, Any]:
        """The fleet's own counts, as an outside observer saw them (JSON-ready): bricks placed
        and dropped on the site, separation losses (and each one: system ids, sim seconds,
        closest horizontal distance in metres), the closest approach (``None``: never within
        the protected height), collisions, and the vehicle that died (``vehicle_died``: the
        :class:`VehicleDied` line, ``None`` if none did). Every pair is checked whenever one of its vehicles
        reports a tick, so this covers the flights up to the vehicles' last ticks."""
        losses = self.separation_losses
        closest = self.min_separation_m
        return {
            "vehicles": self.n, "sim_s": round(self.now_s(), 3) if self.clock is not None else 0.0,
            "bricks": len(self.site), "site_placed": len(self.site.placed_brick_ids()),
            "site_dropped": self.site.dropped_bricks,
            "separation_watched": self.airspace is not None,
            "separation_losses": len(losses),
            "min_separation_m": None if math.isinf(closest) else round(closest, 3),
            "losses": [{"a": x.a, "b": x.b, "start_s": round(x.start_s, 3),
                        "end_s": None if math.isinf(x.end_s) else round(x.end_s, 3),
                        "distance_m": round(x.distance_m, 3),
                        "where": [round(x.where.north_m, 2), round(x.where.east_m, 2), round(x.where.down_m, 2)]}
                       for x in losses],
            "collisions": len(self.collisions),
            "vehicle_died": None if self.failure is None else str(self.failure),
        }

    def _on_loss_start(self, loss: SeparationLoss) -> None:
        if self.on_separation_loss is not None:
            self.on_separation_loss(loss)

    def _on_separation_loss(self, loss: Any) -> None:
        r = self.collision_radius_m
        if r is None or loss.distance_m >= r or self.clock is None or any(c[:2] == (loss.a, loss.b) for c in self.collisions):
            return
        self.collisions.append((loss.a, loss.b, loss.start_s))
        loop = asyncio.get_event_loop()
        for sysid in (loss.a, loss.b):  # they touched: both fall
            k = sysid - self.first_sysid + 1
            if 1 <= k <= self.n:
                loop.call_soon(self.crash, k)

    def crash(self, k: int) -> None:
        """Crash UAV ``k`` now: it falls, loses its brick and stays silent for good."""
        v = self.vehicle(k)
        v.crash(self.now_s())
        self.endpoints[k - 1].poke()

    def outage(self, k: int, duration_s: float) -> None:
        """Silence UAV ``k`` for ``duration_s`` sim seconds from now (it keeps flying)."""
        v = self.vehicle(k)
        v.start_outage(self.now_s(), duration_s)
        self.endpoints[k - 1].poke()

    async def sleep_sim(self, seconds: float) -> None:
        """Sleep ``seconds`` of sim time."""
        await asyncio.sleep(seconds / self.speedup)

    def __repr__(self) -> str:
        signing = ", signing=on" if self.signing else ""
        return f"MockFleet(n={self.n}, speedup={self.speedup}, ports={self.client_ports}{signing}, site={self.site!r})"



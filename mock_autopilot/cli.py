"""Command line of the mock autopilot: ``python -m skymason.mock_autopilot`` / ``skymason mock-autopilot``.

Starts a fleet like N PX4 SITL instances: UAV k is system k, listens on
``--bind-port-base + k - 1`` (18570 + k - 1) and sends to ``--target-host:--target-port + k - 1``
(127.0.0.1:14540 + k - 1), or to ``--target-port`` alone with ``--shared-port``. Runs until
``--duration`` wall seconds have passed, or until SIGINT/SIGTERM; exits 0 then, 2 on bad input.
A vehicle that dies of an exception (:class:`~skymason.mock_autopilot.fleet.VehicleDied`) ends the
mock at once: the other vehicles are stopped, the summary is still printed and written, and the
mock exits 1 with one error line naming the vehicle and the exception.

Faults: ``--crash K@T`` (UAV K crashes at sim second T), ``--outage K@T:D`` (UAV K is silent
from sim second T for D sim seconds), both repeatable; ``--packet-loss PCT``, ``--fail-prob P``.

Layout: by default the vehicles start, and the site has its pick pads, where the deconfliction
plan of the skymason mission that flies them says (the same plan code: centralized, the airspace
plan; ``--strategy decentralized``, the communication-less lanes; for ``--mission-uavs`` UAVs,
``--separation-m``/``--separation-height-m``/``--airspace-margin-m`` as the mission's), printed at
start-up: a line per pick pad, a line per vehicle (system id, ports, spawn point).
``--no-deconflict``: the old layout (a line behind the stock, picks at the stock point).

On exit the mock prints its own counts (bricks placed and dropped, separation losses as it saw
them from its vehicles' physics, the closest approach, collisions); ``--summary-json PATH``
writes them as JSON. Each separation loss is also printed when it starts.

Security: a vehicle answers only its configured client address (``--target-port``; 0 = none,
it answers the first client that connects to it, ``udpout:``) and ground-station address.
``--signing-key KEY`` (64 hex digits or a passphrase, as MAVProxy's ``signing setup``) turns
MAVLink 2 signing on; INJECT_FAILURE over MAVLink is then taken from signed packets only, and
without signing only with ``--allow-fault-injection``.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import asyncio
import contextlib
import signal
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, NoReturn

from skymason.planner.limits import dashdash_value
from skymason.mock_autopilot.errors import ConfigError, FaultSpecError, MockAutopilotError, SiteError
from skymason.mock_autopilot.fleet import DEFAULT_CLIENT_PORT_BASE, DEFAULT_VEHICLE_PORT_BASE, MockFleet, SpawnLayout
from skymason.vehicles.geo import DEFAULT_HOME, GeoOrigin
from skymason.mock_autopilot.gripper import GripperTolerances
from skymason.mock_autopilot.site import Site, site_from_structure
from skymason.planner.limits import MAX_COORD_M, MAX_MISSION_S, MAX_UAVS, check_geo, short
from skymason.planner.separation import Separation, SeparationLoss

if TYPE_CHECKING:
    from skymason.mission.mavlink_backend import MockLayout

__all__ = ["main", "build_parser", "parse_crash", "parse_outage", "load_site", "fleet_from_args", "layout_from_args"]


def parse_crash(spec: str) -> tuple[int, float]:
    """``"K@T"`` -> ``(K, T)``: UAV K crashes at sim second T."""
    try:
        k, t = spec.split("@")
        uav, at = int(k), float(t)
    except ValueError:
        raise FaultSpecError(f"--crash expects K@T (UAV number @ sim seconds), e.g. 2@30, got {short(spec)}") from None
    if not (1 <= uav <= MAX_UAVS and 0 <= at <= MAX_MISSION_S):
        raise FaultSpecError(f"--crash {short(spec)}: UAV numbers are 1..{MAX_UAVS} and times 0..{MAX_MISSION_S:,.0f} "
                             f"sim seconds")
    return uav, at


def parse_outage(spec: str) -> tuple[int, float, float]:
    """``"K@T:D"`` -> ``(K, T, D)``: UAV K is silent from sim second T for D sim seconds."""
    try:
        k, rest = spec.split("@")
        t, d = rest.split(":")
        uav, at, dur = int(k), float(t), float(d)
    except ValueError:
        raise FaultSpecError(f"--outage expects K@T:D (UAV @ start : duration, sim seconds), e.g. 1@10:5, got {short(spec)}") from None
    if not (1 <= uav <= MAX_UAVS and 0 <= at <= MAX_MISSION_S and 0 < dur <= MAX_MISSION_S):
        raise FaultSpecError(f"--outage {short(spec)}: UAV numbers are 1..{MAX_UAVS}, start 0..{MAX_MISSION_S:,.0f} and "
                             f"duration 0 < D <= {MAX_MISSION_S:,.0f} sim seconds")
    return uav, at, dur


def _floats(spec: str, n: int, what: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in spec.split(","))
    except ValueError:
        vals = ()
    if len(vals) != n:
        raise ConfigError(f"{what} expects {n} comma-separated numbers, got {short(spec)}")
    return vals


def load_site(spec: str) -> Site:
    """The site of structure ``spec`` (a ``skymason.planner.library`` name or file), or an empty site for ``"none"``."""
    if spec.lower() == "none":
        return Site([], (0.0, 0.0, 0.0))
    try:
        from skymason.planner.library import load_structure  # lazy: the mock does not need the planner otherwise
    except ImportError as exc:
        raise SiteError(f"cannot load structure {spec!r}: planner.library is not available ({exc}); use --structure none") from None
    try:
        structure = load_structure(spec)
    except (MockAutopilotError, SiteError):
        raise
    except Exception as exc:  # planner errors carry their own clear message
        raise SiteError(f"cannot load structure {spec!r}: {exc}") from None
    return site_from_structure(structure)


def _prefix(prog: str) -> str:
    """``skymason`` for ``skymason mock-autopilot``, else the program name: errors read ``PREFIX: error: ...``."""
    return prog.split(" ", 1)[0]


class _OneLineParser(argparse.ArgumentParser):
    """argparse, with a usage error on one line (and exit status 2)."""

    def error(self, message: str) -> NoReturn:
        text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in f"{message} (see '{self.prog} --help')")
        self.exit(2, f"{_prefix(self.prog)}: error: {text}\n")


def build_parser() -> argparse.ArgumentParser:
    p = _OneLineParser(
        prog="mock-autopilot",
        description="SITL-style multicopter emulator speaking MAVLink 2 over UDP (PX4 or ArduPilot flavour).",
    )
    p.add_argument("--vehicles", "-n", type=int, default=1, metavar="N", help="number of UAVs (system ids 1..N)")
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4", help="heartbeat/mode flavour")
    p.add_argument("--speedup", type=float, default=1.0, metavar="K", help="sim seconds per wall second (like SITL's speed factor)")
    p.add_argument("--fail-prob", type=float, default=0.0, metavar="P", help="gripper failure probability per grab/release")
    p.add_argument("--packet-loss", type=float, default=0.0, metavar="PCT", help="percent of datagrams dropped per direction")
    p.add_argument("--seed", type=int, default=0, help="seed of the gripper and link random streams")
    p.add_argument("--structure", default="icuas2020", metavar="SPEC", help="planner structure name or file for the site; 'none' = empty site")
    p.add_argument("--shared-port", action="store_true", help="all vehicles send to --target-port (one client port)")
    p.add_argument("--target-host", default="127.0.0.1", help="client host (default 127.0.0.1)")
    p.add_argument("--target-port", type=int, default=DEFAULT_CLIENT_PORT_BASE, metavar="PORT",
                   help="client port of UAV 1; UAV k uses PORT + k - 1 (default 14540); the vehicles answer only that "
                        "address; 0 = none: each answers the first client that connects to its port (udpout:), for good")
    p.add_argument("--bind-port-base", type=int, default=DEFAULT_VEHICLE_PORT_BASE, metavar="PORT", help="local port of UAV 1 (k: PORT + k - 1; 0 = any free port; default 18570)")
    p.add_argument("--duration", type=float, default=None, metavar="S", help="exit after S wall seconds (default: run until Ctrl-C)")
    p.add_argument("--crash", action="append", default=[], metavar="K@T", help="UAV K crashes at sim second T (repeatable)")
    p.add_argument("--outage", action="append", default=[], metavar="K@T:D", help="UAV K silent from sim second T for D seconds (repeatable)")
    p.add_argument("--home", default=None, metavar="LAT,LON,ALT", help=f"site origin (default {DEFAULT_HOME.lat_deg},{DEFAULT_HOME.lon_deg},{DEFAULT_HOME.alt_m})")
    p.add_argument("--spawn", default=None, metavar="N,E", help="local NED spawn of UAV 1 (default: 3 m behind the stock, centred, like the simulator)")
    p.add_argument("--spawn-spacing", type=float, default=None, metavar="M", help="eastward distance between spawn points (default 2 m behind the stock, 3 m otherwise)")
    p.add_argument("--speed", type=float, default=2.0, metavar="M_S", help="horizontal speed, m/s")
    p.add_argument("--climb-rate", type=float, default=1.0, metavar="M_S", help="climb and descent rate, m/s")
    p.add_argument("--stock-radius", type=float, default=1.0, metavar="M", help="grab radius around the stock point, metres")
    p.add_argument("--max-wall-rate", type=float, default=50.0, metavar="HZ", help="cap on any stream's wall-clock rate")
    p.add_argument("--gcs-port", type=int, default=14550, metavar="PORT",
                   help="a second, ground-station link per vehicle, sending to PORT like PX4 SITL's (QGroundControl, "
                        "MAVProxy --master=udpin:127.0.0.1:PORT watch while skymason flies); 0 = none (default: 14550)")
    p.add_argument("--no-site", dest="builtin_site", action="store_false", default=True,
                   help="no built-in site: a plain autopilot as real firmware (DO_GRIPPER moves the gripper servo, "
                        "ACCEPTED; no TUNNEL site state, no GRASP sensor); run 'skymason site --watch "
                        "udpin:127.0.0.1:GCS_PORT' to decide the bricks")
    p.add_argument("--first-sysid", type=int, default=1, metavar="ID",
                   help="system id of the first vehicle (the k-th is ID + k - 1), for several mock processes (default 1)")
    p.add_argument("--profile", choices=("default", "strict"), default="default",
                   help="strict: not armable for 3 s after boot, mode switches denied while disarmed, "
                        "take-off to MIS_TAKEOFF_ALT whatever is asked (a stricter, PX4-like start-up)")
    p.add_argument("--signing-key", metavar="KEY", default=None,
                   help="MAVLink 2 signing: 64 hex digits, or a passphrase (its SHA-256, as MAVProxy's 'signing setup'); "
                        "every packet sent is signed, unsigned / badly signed / replayed packets are dropped and counted")
    p.add_argument("--allow-fault-injection", action="store_true",
                   help="without signing, accept INJECT_FAILURE (GPS, battery, RC and datalink loss, motor off; see the "
                        "mock's README) from the configured link addresses "
                        "(default: DENIED; with --signing-key it is accepted from signed packets)")
    d = p.add_argument_group("layout: where the vehicles start and the pick pads are (as the mission that flies them)")
    d.add_argument("--deconflict", action=argparse.BooleanOptionalAction, default=True,
                   help="lay the spawn points and pick pads out as the deconfliction plan of the skymason mission "
                        "that flies this fleet (skymason run's --deconflict, with the --strategy, --separation-m, "
                        "--separation-height-m and --airspace-margin-m given here, which must be the mission's); "
                        "--no-deconflict: the old layout, a line behind the stock and picks at the stock point "
                        "(default: on)")
    d.add_argument("--strategy", choices=("centralized", "decentralized"), default="centralized",
                   help="the mission's strategy: centralized = the airspace plan's pads, decentralized = the "
                        "communication-less lanes' (default: centralized)")
    d.add_argument("--separation-m", type=float, default=1.5, metavar="M",
                   help="radius of each vehicle's protected cylinder, metres: the volume the mock watches for "
                        "separation losses, and the plan's (default: 1.5, as skymason run)")
    d.add_argument("--separation-height-m", type=float, default=2.0, metavar="M",
                   help="height of the protected cylinder, metres (default: 2.0, as skymason run)")
    d.add_argument("--airspace-margin-m", type=float, default=None, metavar="M",
                   help="the deconfliction plan's margin over the protected volumes, metres (default: the "
                        "mission's for MAVLink vehicles, 1.0)")
    d.add_argument("--mission-uavs", type=int, default=None, metavar="N",
                   help="UAVs of the mission the layout is for, when several mock processes (--first-sysid) fly one "
                        "mission (default: first-sysid + vehicles - 1)")
    p.add_argument("--summary-json", default=None, metavar="PATH",
                   help="on exit, write the mock's own counts there as JSON: bricks placed and dropped, separation "
                        "losses (each one), the closest approach, collisions")
    p.add_argument("--quiet", "-q", action="store_true", help="print nothing but errors")
    return p


def layout_from_args(args: argparse.Namespace) -> MockLayout | None:
    """The deconfliction layout of the mission the parsed command line's fleet is for
    (:func:`skymason.mission.mavlink_backend.mock_layout`, the in-process mock's too), or
    ``None``: ``--no-deconflict``, or no structure (``--structure none``)."""
    if not args.deconflict or args.structure.lower() == "none":
        return None
    uavs = args.mission_uavs if args.mission_uavs is not None else args.first_sysid + args.vehicles - 1
    if not 1 <= uavs <= MAX_UAVS or args.first_sysid + args.vehicles - 1 > uavs:
        raise ConfigError(f"--mission-uavs {uavs}: the mission's UAVs must include this fleet's, system ids "
                          f"{args.first_sysid}..{args.first_sysid + args.vehicles - 1} (and be at most {MAX_UAVS})")
    try:  # lazy: the mock needs the mission's plan code only for this
        from skymason.mission.config import MissionConfig
        from skymason.mission.mavlink_backend import mock_layout
        from skymason.mission.runner import prepare
    except ImportError as exc:
        raise SiteError(f"cannot lay out the deconfliction plan: skymason.mission is not available ({exc}); "
                        "use --no-deconflict") from None
    cfg = MissionConfig(structure=args.structure, uavs=uavs, strategy=args.strategy, deconflict=True,
                        separation_m=args.separation_m, separation_height_m=args.separation_height_m,
                        airspace_margin_m=args.airspace_margin_m, cruise_speed_m_s=args.speed)
    try:
        cfg.validate()
    except ValueError as exc:  # the mission's option names are the mock's
        raise ConfigError(str(exc)) from None
    try:
        prep = prepare(cfg)
    except Exception as exc:  # planner errors carry their own clear message
        raise SiteError(f"cannot load structure {args.structure!r}: {exc}") from None
    try:
        return mock_layout(cfg, prep)
    except (MockAutopilotError, SiteError):
        raise
    except Exception as exc:  # the plan's errors (too few pick pads, ...) too
        raise SiteError(f"cannot lay out structure {args.structure!r} for {uavs} UAVs ({args.strategy} deconfliction; "
                        f"--no-deconflict for the old layout): {exc}") from None


def fleet_from_args(args: argparse.Namespace, layout: MockLayout | None = None) -> MockFleet:
    """The (unstarted) fleet the parsed command line describes, laid out by ``layout``
    (default: :func:`layout_from_args`)."""
    n = args.vehicles
    if layout is None:
        layout = layout_from_args(args)
    site = layout.site if layout is not None else load_site(args.structure)
    crashes: dict[int, float] = {}
    for c in args.crash:
        uav, at = parse_crash(c)
        if uav in crashes:
            raise FaultSpecError(f"--crash: UAV {uav} crashes twice ({uav}@{crashes[uav]:g} and {short(c)}); "
                                 f"give one --crash per UAV")
        crashes[uav] = at
    outages = [parse_outage(o) for o in args.outage]
    home = GeoOrigin(*_floats(args.home, 3, "--home")) if args.home else DEFAULT_HOME
    problem = check_geo(*home)
    if problem is not None:
        raise ConfigError(f"--home {short(args.home)}: {problem}")
    if args.spawn_spacing is not None and not abs(args.spawn_spacing) * max(n - 1, 1) <= MAX_COORD_M:
        raise ConfigError(f"--spawn-spacing: the spawn line must stay within {MAX_COORD_M:,.0f} m, got "
                          f"{args.spawn_spacing}")
    if args.spawn:
        north, east = _floats(args.spawn, 2, "--spawn")
        if not (abs(north) <= MAX_COORD_M and abs(east) <= MAX_COORD_M):
            raise ConfigError(f"--spawn {short(args.spawn)}: north and east must be within {MAX_COORD_M:,.0f} m")
        spawn = SpawnLayout(north, east, 3.0 if args.spawn_spacing is None else args.spawn_spacing)
    elif layout is not None and args.spawn_spacing is None:  # UAV k (system id first_sysid + k - 1): the plan's
        spawn = SpawnLayout.at(layout.spawn.position(args.first_sysid + k - 1) for k in range(1, n + 1))
    elif site.slots:
        spawn = SpawnLayout.behind_stock(site.stock, n, spacing_m=2.0 if args.spawn_spacing is None else args.spawn_spacing)
    else:
        spawn = SpawnLayout(spacing_m=3.0 if args.spawn_spacing is None else args.spawn_spacing)
    if args.target_port == 0 and args.shared_port:
        raise ConfigError("--shared-port needs a --target-port to send to")
    return MockFleet(
        n, site=site, autopilot=args.autopilot, speedup=args.speedup, fail_prob=args.fail_prob,
        packet_loss_pct=args.packet_loss, seed=args.seed, shared_port=args.shared_port, host=args.target_host,
        client_port_base=args.target_port, bind_port_base=args.bind_port_base, home=home, spawn=spawn,
        horizontal_speed_m_s=args.speed, climb_rate_m_s=args.climb_rate, descent_rate_m_s=args.climb_rate,
        gripper=GripperTolerances(stock_radius_m=args.stock_radius), crashes=crashes, outages=outages,
        max_wall_rate_hz=args.max_wall_rate, profile=args.profile, gcs_port=args.gcs_port or None,
        first_sysid=args.first_sysid, client_link="udpout" if args.target_port == 0 else "udpin",
        signing_key=args.signing_key if args.signing_key is not None else (os.environ.get("SKYMASON_SIGNING_KEY") or None),
        allow_fault_injection=args.allow_fault_injection,
        separation=Separation(args.separation_m, args.separation_height_m),
        builtin_site=args.builtin_site,
    )


def _ned(p: tuple[float, float, float]) -> str:
    return f"NED ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f})"


def _layout_line(fleet: MockFleet, layout: MockLayout | None, args: argparse.Namespace | None) -> str:
    if layout is not None:
        text = layout.describe()
        if args is not None and (args.spawn is not None or args.spawn_spacing is not None):
            text += "; spawn points from --spawn/--spawn-spacing, not the plan's"
        return text
    if args is not None and not args.deconflict:
        return "not deconflicted (--no-deconflict): spawn points from the options, picks at the stock point"
    return "no deconfliction layout" + (" (no structure)" if not fleet.site.slots else "")


def _print_banner(fleet: MockFleet, layout: MockLayout | None, args: argparse.Namespace | None) -> None:
    print(f"mock-autopilot: {fleet.n} x {fleet.configs[0].autopilot}, speedup {fleet.speedup:g}, {fleet.site!r}", flush=True)
    o = fleet.site_origin
    print(f"  site origin {o.lat_deg:.7f},{o.lon_deg:.7f},{o.alt_m:g}: fly with --origin "
          f"{o.lat_deg:.7f},{o.lon_deg:.7f},{o.alt_m:g} (each vehicle's home is its spawn point)", flush=True)
    if fleet.signing:
        print("  MAVLink 2 signing on (key not shown): unsigned, badly signed and replayed packets are dropped",
              flush=True)
    print(f"  layout: {_layout_line(fleet, layout, args)}", flush=True)
    for i, pad in enumerate(fleet.site.pads, start=1):
        print(f"  pick pad {i}: {_ned(pad)}", flush=True)
    for i, (v, (host, port)) in enumerate(zip(fleet.vehicles, fleet.vehicle_addresses)):
        p = v.position
        g = fleet.endpoints[i].gcs_address
        gcs = f"; ground station {g[0]}:{g[1]} -> {fleet.host}:{fleet.gcs_port}" if g else ""
        to = (f"sends to {fleet.host}:{fleet.client_ports[i]}" if fleet.client_ports
              else f"answers the first client that connects (udpout:{host}:{port})")
        print(f"  UAV {v.system_id}: listens {host}:{port}, {to}{gcs}, "
              f"spawn {_ned((p.north_m, p.east_m, p.down_m))}", flush=True)


def _print_loss(loss: SeparationLoss) -> None:
    w = loss.where
    print(f"  separation loss: UAV {loss.a} and UAV {loss.b} from sim {loss.start_s:.2f} s, "
          f"{loss.distance_m:.2f} m apart at {_ned((w.north_m, w.east_m, w.down_m))}", flush=True)


def _print_summary(s: dict[str, Any]) -> None:
    closest = "-" if s["min_separation_m"] is None else f"{s['min_separation_m']:.2f} m"
    watched = "" if s["separation_watched"] else " (not watched)"
    print(f"mock-autopilot: end at sim {s['sim_s']:.1f} s: {s['site_placed']}/{s['bricks']} bricks placed, "
          f"{s['site_dropped']} dropped; separation losses {s['separation_losses']}{watched} (closest {closest}); "
          f"collisions {s['collisions']}", flush=True)


async def _run(fleet: MockFleet, duration: float | None, quiet: bool, layout: MockLayout | None = None,
               args: argparse.Namespace | None = None) -> dict[str, Any]:
    """Run ``fleet`` until ``duration`` wall seconds, SIGINT/SIGTERM or a vehicle's death
    (:attr:`MockFleet.failure`); returns its :meth:`MockFleet.summary`."""
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    installed = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
            loop.add_signal_handler(sig, stop.set)
            installed.append(sig)
    try:
        if not quiet:
            fleet.on_separation_loss = _print_loss
        async with fleet:
            if not quiet:
                _print_banner(fleet, layout, args)
            waits = [asyncio.ensure_future(stop.wait()), asyncio.ensure_future(fleet.wait_failure())]
            try:
                await asyncio.wait(waits, timeout=duration, return_when=asyncio.FIRST_COMPLETED)
            finally:
                for w in waits:
                    w.cancel()
            summary = fleet.summary()
            if not quiet:
                _print_summary(summary)
            return summary
    finally:
        for sig in installed:
            loop.remove_signal_handler(sig)


class _OneLineFormatter(logging.Formatter):
    """``PREFIX: message`` on one line; an exception as its type and message, no traceback."""

    def __init__(self, prefix: str) -> None:
        super().__init__()
        self.prefix = prefix

    def format(self, record: logging.LogRecord) -> str:
        text = record.getMessage()
        exc = record.exc_info[1] if record.exc_info else None
        if exc is not None:
            text += f": {type(exc).__name__}: {exc}"
        text = " ".join("".join(c if c.isprintable() else repr(c)[1:-1] for c in part) for part in text.split())
        return f"{self.prefix}: {text}"


def _log_to_stderr(prefix: str) -> logging.Handler:
    """The mock's warnings on stderr, one line each; the fleet's record of a dead vehicle is
    left out (:func:`main` says that one, as its error)."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_OneLineFormatter(prefix))
    handler.addFilter(lambda record: not getattr(record, "vehicle_died", False))
    logging.getLogger("skymason.mock_autopilot").addHandler(handler)
    return handler


def _write_summary(path: str, summary: dict[str, Any]) -> None:
    with open(path, "w", encoding="utf-8") as f:
        json.dump(summary, f)
        f.write("\n")


def _ranges(a: argparse.Namespace) -> list[tuple[str, float, float, float]]:
    """(option, value, lowest, highest) of the mock's numeric options (limits of the mock's own)."""
    return [("--speedup", a.speedup, 0.0, 1e6), ("--fail-prob", a.fail_prob, 0.0, 1.0),
            ("--packet-loss", a.packet_loss, 0.0, 100.0), ("--speed", a.speed, 0.0, 100.0),
            ("--climb-rate", a.climb_rate, 0.0, 100.0), ("--stock-radius", a.stock_radius, 0.0, 100.0),
            ("--max-wall-rate", a.max_wall_rate, 0.0, 10_000.0), ("--separation-m", a.separation_m, 0.0, 100.0),
            ("--separation-height-m", a.separation_height_m, 0.0, 100.0),
            *([("--airspace-margin-m", a.airspace_margin_m, 0.0, 20.0)] if a.airspace_margin_m is not None else [])]


_POSITIVE = {"--speedup", "--speed", "--climb-rate", "--max-wall-rate", "--separation-m", "--separation-height-m"}


def main(argv: Sequence[str] | None = None, prog: str | None = None) -> int:
    """Run the mock fleet; returns the exit status (0 ok, 1 a vehicle died, 2 bad arguments or ports)."""
    parser = build_parser()
    if prog:
        parser.prog = prog
    bad = dashdash_value(sys.argv[1:] if argv is None else argv)
    if bad is not None:
        print(f"{parser.prog}: error: {bad.split('=', 1)[0]}: '--' is not a value", file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    try:
        if not 1 <= args.vehicles <= MAX_UAVS:
            raise ConfigError(f"--vehicles must be 1..{MAX_UAVS} (MAVLink system ids), got {args.vehicles}")
        if args.duration is not None and not 0 <= args.duration <= MAX_MISSION_S:
            raise ConfigError(f"--duration must be 0..{MAX_MISSION_S:,.0f} seconds, got {args.duration}")
        for option, v, lo, hi in _ranges(args):
            if not (lo <= v <= hi) or (lo == 0 and v == 0 and option in _POSITIVE):  # NaN fails too
                rule = f"0 < x <= {hi:g}" if option in _POSITIVE else f"{lo:g} <= x <= {hi:g}"
                raise ConfigError(f"{option} must be a number {rule}, got {v}")
        layout = layout_from_args(args)
        fleet = fleet_from_args(args, layout)
        handler = _log_to_stderr(parser.prog)
        try:
            summary = asyncio.run(_run(fleet, args.duration, args.quiet, layout, args))
        finally:
            logging.getLogger("skymason.mock_autopilot").removeHandler(handler)
        if args.summary_json:
            _write_summary(args.summary_json, summary)
        if fleet.failure is not None:
            text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(fleet.failure))
            print(f"{_prefix(parser.prog)}: error: {text}", file=sys.stderr)
            return 1
    except (MockAutopilotError, SiteError, OSError) as exc:  # OSError: a port in use, a host that does not resolve...
        text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(exc))
        print(f"{_prefix(parser.prog)}: error: {text}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 0
    return 0

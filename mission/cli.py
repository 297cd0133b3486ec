"""The ``skymason`` command line.

``skymason run``      fly a mission (simulated by default) and report its metrics;
``skymason graph``    print or draw a structure's assembly graph;
``skymason experiment table1``  reproduce the paper's Table I by Monte Carlo.

UAVs are numbered 1..N everywhere, as their MAVLink system ids. User errors print one line
(``skymason: error: ...``) and exit with status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import os
import asyncio
import json
import signal
import sys
import time
from collections.abc import Awaitable, Callable, Sequence
from typing import TYPE_CHECKING, NoReturn, TypeVar

from skymason.mock_autopilot.errors import MockAutopilotError
from skymason.planner.errors import SkymasonError
from skymason.planner.heuristics import heuristic_names
from skymason.planner.limits import MAX_JOBS, MAX_RUNS, MAX_UAVS, check_geo, dashdash_value, short
from skymason._version import __version__
from skymason.mission.config import PRESETS, ConfigError, MissionConfig, parse_crash, parse_outage, preset
from skymason.mission.metrics import MissionResult
from skymason.vehicles.flight_profile import FlightProfile

if TYPE_CHECKING:
    from skymason.vehicles.geo import GeoOrigin

__all__ = ["main", "build_parser"]

T = TypeVar("T")


class _OneLineParser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (``skymason: error: ...``, exit 2), like every
    other user error."""

    def error(self, message: str) -> NoReturn:
        command = self.prog.split(" ", 1)[1] + " " if " " in self.prog else ""
        _say(f"{message} (see 'skymason {command}--help')")
        self.exit(2)


def _say(message: object) -> None:
    """Print a user error as exactly one line on stderr (control characters escaped)."""
    text = str(message)
    text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)
    print(f"skymason: error: {text}", file=sys.stderr)


_FILE_OPTIONS = ("events", "plot", "out", "journal")
"""Options that name a file to write: an empty name is refused, not taken for 'none'."""


_PICTURES = (".png", ".pdf", ".svg", ".svgz", ".eps", ".ps", ".jpg", ".jpeg", ".tif", ".tiff", ".webp", ".gif", ".pgf")


def _check_file_options(a: argparse.Namespace) -> None:
    from pathlib import Path

    for name in _FILE_OPTIONS:
        v = getattr(a, name, None)
        if v is not None and (not v.strip() or "\0" in v):
            raise ConfigError(f"--{name}: needs a file name, got {short(v)}")
        picture = name == "plot" or (name == "out" and getattr(a, "command", None) in ("graph", "partition"))
        if v is not None and picture and Path(v).suffix.lower() not in _PICTURES:
            raise ConfigError(f"--{name} {short(v)}: a picture file name ends in {', '.join(_PICTURES)}")


_PRESET_OPTIONS = {"heuristic": "heuristic", "risky": "risky", "fault_margin_s": "fault_margin",
                   "link_timeout_s": "link_timeout", "threshold_s": "threshold", "policy": "policy", "takeover": "takeover",
                   "progress_reports": "progress_reports", "wake_on_change": "wake_on_change"}
"""MissionConfig field -> command-line option (dest) that a preset sets."""


def _preset_defaults(name: str | None) -> dict[str, object]:
    """The option defaults of preset ``name`` (explicit options still win)."""
    if name is None:
        return {}
    out = {}
    for k, v in preset(name).items():
        out[_PRESET_OPTIONS[k]] = 0.0 if k == "link_timeout_s" and v is None else v
    return out


def _add_mission_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", choices=sorted(PRESETS), default=None,
                   help="named settings, overridden by the options given: paper = Umili et al.'s (h3 + risky, "
                        "no fault margin, failures noticed only through completion beliefs, uniform policy)")
    p.add_argument("--structure", default="icuas2020",
                   help="built-in name (icuas2020, mbzirc2020), 'gen:segments=S,layers=L,length=M,seed=K' or a .yaml/.toml file (default: icuas2020)")
    p.add_argument("--uavs", type=int, default=3, help="number of UAVs, numbered 1..N (default: 3)")
    p.add_argument("--strategy", choices=["centralized", "decentralized"], default="centralized",
                   help="allocation strategy (default: centralized)")
    p.add_argument("--heuristic", default="h4", help=f"brick choice heuristic: {', '.join(heuristic_names())} (default: h4, critical path first; the paper's best was h3)")
    p.add_argument("--risky", action=argparse.BooleanOptionalAction, default=True,
                   help="allow risky allocations (default: on)")
    p.add_argument("--fail-prob", type=float, default=0.25, metavar="P", help="pick/place failure probability (default: 0.25)")
    p.add_argument("--seed", type=int, default=0, help="random seed; same seed, same run (default: 0)")
    p.add_argument("--crash", action="append", default=[], metavar="UAV@SECONDS", help="UAV crashes for good at that time (repeatable)")
    p.add_argument("--outage", action="append", default=[], metavar="UAV@SECONDS:DURATION",
                   help="UAV stops at SECONDS for DURATION seconds (repeatable)")
    p.add_argument("--speed", type=float, default=2.0, metavar="M_S", help="cruise speed, m/s (default: 2.0)")
    p.add_argument("--pick-s", type=float, default=4.2, help="duration of one pick attempt, s (default: 4.2)")
    p.add_argument("--place-s", type=float, default=4.2, help="duration of one place attempt, s (default: 4.2)")
    p.add_argument("--fault-margin", type=float, default=30.0, metavar="S",
                   help="overrun past a task's completion belief before its UAV is presumed failed, s (default: 30)")
    p.add_argument("--wait", type=float, default=1.0, metavar="S", help="retry delay of wait/hold replies, s (default: 1)")
    p.add_argument("--max-attempts", type=int, default=20, metavar="N",
                   help="grasps (and releases) of one brick a UAV tries before it takes its gripper for broken, "
                        "retires and has its task re-allocated; 0 = no cap (default: 20)")
    p.add_argument("--no-progress-reports", dest="progress_reports", action="store_false", default=True,
                   help="centralized: robots speak only to ask for work and to report a placement (the paper's "
                        "setting); by default each grasp or release attempt tells the planner the robot is alive, so "
                        "a slow robot (a lossy link) is not taken for failed")
    p.add_argument("--wake-on-change", action=argparse.BooleanOptionalAction, default=True,
                   help="centralized: a UAV with nothing to do waits for the planner's next change that can give it "
                        "work (a placement, a release), asking again only every 10 x --wait seconds as a fallback; "
                        "--no-wake-on-change: ask again every --wait seconds, as in the paper (default: on)")
    p.add_argument("--deconflict", action="store_true",
                   help="keep the UAVs apart: a pick pad per UAV, and every flight a route (straight, square to the "
                        "wall, or over a transit layer) granted only clear of the airspace every other UAV holds; "
                        "simulated and MAVLink vehicles alike")
    p.add_argument("--airspace-margin-m", type=float, default=None, metavar="M",
                   help="deconfliction's margin over the protected volumes, metres: a vehicle's tracking error and "
                        "arrival tolerance (default: 0.05 simulated, 1.0 MAVLink)")
    p.add_argument("--separation-m", type=float, default=1.5, metavar="M",
                   help="radius of each UAV's protected cylinder, metres: two UAVs closer than twice that "
                        "horizontally and --separation-height-m vertically lose separation (default: 1.5)")
    p.add_argument("--separation-height-m", type=float, default=2.0, metavar="M",
                   help="height of the protected cylinder, metres (default: 2.0)")
    p.add_argument("--stall-timeout", type=float, default=240.0, metavar="S",
                   help="end a mission in which no UAV has made progress for S mission seconds (every UAV crashed, "
                        "retired or unreachable); 0 = never (default: 240)")
    p.add_argument("--confirm-place", action="store_true",
                   help="a release counts as a placement only once the site observation shows the brick on the wall "
                        "(else another brick is fetched): for grippers and sensors that can be wrong")
    p.add_argument("--link-timeout", type=float, default=3.0, metavar="S",
                   help="simulated vehicles: silence after which the link reports a UAV lost; 0 = never, so only the "
                        "planner's completion beliefs detect failures, as in the paper (default: 3)")
    d = p.add_argument_group("communication-less strategy (--strategy decentralized)")
    d.add_argument("--threshold", type=float, default=5.0, metavar="S",
                   help="re-allocation threshold: how long a UAV observes a blocked risky brick before taking over (default: 5)")
    d.add_argument("--partition", default="metis", metavar="METHOD",
                   help=f"offline partition: {', '.join(_partition_names())} (default: metis)")
    d.add_argument("--partition-budget", type=float, default=None, metavar="S",
                   help="wall-clock seconds the metis partition may search before take-off; it then flies the best "
                        "found so far (default: no time limit, a work-bounded search that gives the same partition on "
                        "every machine)")
    d.add_argument("--policy", default="uniform", metavar="NAME",
                   help="decision between best safe and best risky brick: uniform (paper), cautious, unblocking (default: uniform)")
    d.add_argument("--takeover", choices=["threshold", "progress"], default="threshold",
                   help="threshold: the paper's re-allocation; progress: also require that no brick of the owner's subset "
                        "appeared for --liveness seconds (default: threshold)")
    d.add_argument("--liveness", type=float, default=25.0, metavar="S",
                   help="with --takeover progress: silence of an owner's subset before it is presumed failed (default: 25)")


def _config(a: argparse.Namespace, **over: object) -> MissionConfig:
    kw = dict(
        structure=a.structure, uavs=a.uavs, strategy=a.strategy, heuristic=a.heuristic, risky=a.risky,
        fail_prob=a.fail_prob, seed=a.seed, crashes=tuple(parse_crash(c) for c in a.crash),
        outages=tuple(parse_outage(o) for o in a.outage), cruise_speed_m_s=a.speed, pick_s=a.pick_s,
        place_s=a.place_s, fault_margin_s=a.fault_margin, wait_s=a.wait, threshold_s=a.threshold,
        max_attempts=a.max_attempts, confirm_place=a.confirm_place, stall_timeout_s=a.stall_timeout,
        progress_reports=a.progress_reports, separation_m=a.separation_m, separation_height_m=a.separation_height_m,
        deconflict=a.deconflict, airspace_margin_m=a.airspace_margin_m, wake_on_change=a.wake_on_change,
        link_timeout_s=a.link_timeout or None,
        partition=a.partition, partition_budget_s=a.partition_budget, policy=a.policy, takeover=a.takeover, liveness_s=a.liveness,
    )
    kw.update(over)
    return MissionConfig(**kw)


def _partition_names() -> list[str]:
    from skymason.planner.partition import partition_methods

    return list(partition_methods())


def build_parser(preset_name: str | None = None) -> argparse.ArgumentParser:
    """The command line; ``preset_name`` sets the defaults of a preset (``--preset``)."""
    parser = _OneLineParser(prog="skymason", description="Cooperative brick construction with a team of UAVs.")
    parser.add_argument("--version", action="version", version=f"skymason {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser("run", help="fly a mission and report its metrics")
    _add_mission_options(run)
    run.add_argument("--events", metavar="FILE", help="write the event log as JSON Lines to FILE")
    run.add_argument("--journal", metavar="FILE", default=None,
                     help="keep a durable mission journal (SQLite) in FILE, written as the mission goes, so that "
                          "'skymason run --resume FILE' can continue the mission if this process dies")
    run.add_argument("--resume", metavar="JOURNAL", default=None,
                     help="continue the mission of this journal (its options come from the journal; only --json "
                          "and --plot may be added)")
    run.add_argument("--json", action="store_true", help="print one JSON summary object")
    run.add_argument("--plot", metavar="FILE.png", default=None,
                     help="draw the mission: a Gantt chart of the UAVs' states over the wall, bricks coloured by "
                          "the time they were placed")
    _add_backend_options(run, default="sim")
    run.add_argument("--connect", action="append", default=[], metavar="URL",
                     help="MAVLink connection string, one per UAV (UAV k = k-th) or one shared: udpin:HOST:PORT, "
                          "udpout:HOST:PORT, tcp:HOST:PORT, serial:DEVICE:BAUD (MAVSDK: udpin://HOST:PORT)")
    run.add_argument("--signing-key", metavar="KEY",
                     help="MAVLink 2 signing (pymavlink backend): 64 hex digits, or a passphrase (its SHA-256, as "
                          "MAVProxy's 'signing setup'); outgoing packets signed, unsigned or badly signed ones refused; "
                          "or set $SKYMASON_SIGNING_KEY, which the process list does not show")
    run.add_argument("--origin", metavar="LAT,LON,ALT", default=None,
                     help="MAVLink vehicles: the site origin (the structure's local NED origin) in degrees and metres "
                          "AMSL; every vehicle flies in this one frame (default: the structure file's origin, else UAV "
                          "1's home position)")
    run.set_defaults(func=cmd_run, **_preset_defaults(preset_name))

    demo = sub.add_parser("demo", help="start a mock autopilot fleet and fly the mission on it over MAVLink")
    _add_mission_options(demo)
    _add_backend_options(demo, default="mavlink")
    demo.add_argument("--autopilot", choices=["px4", "ardupilot"], default="px4", help="mock heartbeat flavour")
    demo.add_argument("--packet-loss", type=float, default=0.0, metavar="PCT", help="mock packet loss per link, percent")
    demo.add_argument("--signing-key", metavar="KEY", default=None,
                      help="MAVLink 2 signing on both ends, the mock and the mission (pymavlink backend): 64 hex digits "
                           "or a passphrase (or $SKYMASON_SIGNING_KEY)")
    demo.add_argument("--mock-profile", choices=["default", "strict"], default="default",
                      help="strict: a PX4-like start-up (not armable for 3 s, modes denied while disarmed, take-off to "
                           "MIS_TAKEOFF_ALT) and a gripper whose ACK only says the actuator moved (use --grasp sensor)")
    demo.add_argument("--events", metavar="FILE")
    demo.add_argument("--json", action="store_true")
    demo.set_defaults(func=cmd_demo, speedup_default=20.0, **_preset_defaults(preset_name))

    sub.add_parser("mock-autopilot", help="run the SITL-style mock autopilot fleet (skymason mock-autopilot --help)",
                   add_help=False)

    graph = sub.add_parser("graph", help="print or draw a structure's assembly graph")
    graph.add_argument("--structure", default="icuas2020")
    graph.add_argument("--json", action="store_true", help='print {"bricks": [...], "edges": [[i, j], ...]}')
    graph.add_argument("--out", default=None, metavar="PNG", help="picture file (default: <structure>-graph.png)")
    graph.set_defaults(func=cmd_graph)

    part = sub.add_parser("partition", help="the offline partition of the communication-less strategy (Fig. 7)")
    part.add_argument("--structure", default="icuas2020")
    part.add_argument("--uavs", type=int, default=3)
    part.add_argument("--method", default="metis", help=f"{', '.join(_partition_names())} (default: metis)")
    part.add_argument("--seed", type=int, default=0)
    part.add_argument("--budget", type=float, default=None, metavar="S",
                      help="wall-clock seconds the metis search may take (default: no time limit, same result everywhere)")
    part.add_argument("--json", action="store_true", help="print the partition and its inter-dependencies as JSON")
    part.add_argument("--out", default=None, metavar="PNG", help="picture file (default: <structure>-partition.png)")
    part.set_defaults(func=cmd_partition)

    faults = sub.add_parser("faults", help="a seeded campaign of missions under faults, kills and resumes, checked "
                                           "for broken invariants, stalls and crashes")
    faults.add_argument("--runs", type=int, default=1000, metavar="N", help="simulated scenarios (default: 1000)")
    faults.add_argument("--mock", type=int, default=0, metavar="M",
                        help="scenarios flown over MAVLink on the mock autopilot, with packet loss (default: 0)")
    faults.add_argument("--seed", type=int, default=0, help="campaign seed (default: 0)")
    faults.add_argument("--jobs", type=int, default=0, metavar="J", help="worker processes (default: every core)")
    faults.add_argument("--json", action="store_true", help="print the tally as one JSON object")
    faults.set_defaults(func=cmd_faults)

    exp = sub.add_parser("experiment", help="Monte Carlo experiments of the paper's section VI")
    exp.add_argument("name", choices=["table1", "fig11", "partitions", "optimal"],
                     help="table1: centralized, h0-h3 without and h3 with risky allocations, then h4; fig11: "
                          "communication-less, thresholds 1..10 s; partitions: offline partitions (Fig. 7) on eq. 10 and "
                          "makespan; optimal: every strategy at p = 0 against an optimal schedule by CP-SAT "
                          "(pip install 'skymason[opt]')")
    exp.add_argument("--structure", default=None,
                     help="default: icuas2020 (optimal: icuas2020 and mbzirc2020)")
    exp.add_argument("--uavs", type=int, default=None, help="default: 3 (optimal: 2, 3 and 5)")
    exp.add_argument("--time-limit", type=float, default=30.0, metavar="S",
                     help="optimal: CP-SAT time limit per structure and UAV count, s (default: 30)")
    exp.add_argument("--runs", type=int, default=100, help="missions per row, seeds 0..RUNS-1 (default: 100)")
    exp.add_argument("--fail-prob", type=float, default=0.25)
    exp.add_argument("--preset", choices=sorted(PRESETS), default=None,
                     help="apply a preset's settings to every row (a row's own heuristic/risky/threshold still win)")
    exp.add_argument("--jobs", type=int, default=0, help="worker processes, one pool for the whole experiment; "
                                                         "1 = in this process (default: all cores); with "
                                                         "--executor dask: the local cluster's workers")
    exp.add_argument("--executor", choices=["local", "dask"], default="local",
                     help="table1/fig11/partitions: local = a process pool on this machine (default); dask = Dask "
                          "distributed, a local cluster of --jobs workers on 127.0.0.1 or the scheduler of "
                          "--scheduler (pip install 'skymason[dask]'); same seeds, same results")
    exp.add_argument("--scheduler", default=None, metavar="ADDRESS",
                     help="with --executor dask: a running Dask scheduler, tcp://HOST:PORT, whose workers have "
                          "skymason installed (default: a local cluster)")
    exp.add_argument("--takeover", choices=["threshold", "progress"], default=None,
                     help="fig11/partitions (default: the preset's, else threshold)")
    exp.add_argument("--thresholds", default=None, metavar="S,S,...",
                     help="fig11: re-allocation thresholds, s, comma-separated (default: 1,2,...,10)")
    exp.add_argument("--out", default=None, metavar="DIR",
                     help="directory for the results: table1 -> table1.md/.csv/.json/.png (default: results/table1); "
                          "fig11 -> fig11.png/.csv/.json (default: results/fig11); partitions -> .csv/.json (only with --out)")
    exp.add_argument("--json", action="store_true", help="print the rows as JSON")
    exp.set_defaults(func=cmd_experiment)
    return parser


def _add_backend_options(p: argparse.ArgumentParser, default: str) -> None:
    choices = ["sim", "mavlink", "mavsdk"] if default == "sim" else ["mavlink", "mavsdk"]
    p.add_argument("--backend", choices=choices, default=default,
                   help=f"vehicles: sim (in-process, virtual time), mavlink (pymavlink), mavsdk (default: {default})")
    p.add_argument("--grasp", choices=["ack", "sensor", "unconfirmed"], default="ack",
                   help="MAVLink vehicles: what tells a grasp or release worked: ack (the DO_GRIPPER ACK, skymason's "
                        "mock), sensor (a grasp sensor's NAMED_VALUE_INT GRASP; a real autopilot's ACK only says the "
                        "actuator moved), unconfirmed (trust the actuator) (default: ack)")
    p.add_argument("--gripper-offset", type=float, default=0.0, metavar="M",
                   help="MAVLink vehicles: how far below the vehicle's position its gripper point is, m (default: 0)")
    p.add_argument("--min-clearance", type=float, default=0.0, metavar="M",
                   help="MAVLink vehicles: refuse a grasp that brings the vehicle lower than this above the ground, m "
                        "(a land detector disarms below ~0.3 m; default: 0 = no check)")
    p.add_argument("--speedup", type=float, default=None, metavar="K",
                   help="mission clock speed factor, to match an autopilot run K times faster than real time "
                        "(default: 1 for run, 20 for demo)")


def _speedup(a: argparse.Namespace, default: float) -> float:
    k = default if a.speedup is None else a.speedup
    if not (k > 0 and k < 1e6):
        raise ConfigError(f"--speedup must be a positive factor, got {k}")
    return k


def cmd_run(a: argparse.Namespace) -> int:
    from skymason.mission.events import EventLog
    from skymason.mission.runner import simulate

    cfg = _config(a)
    cfg.validate()
    _load_structure(cfg)
    key = None
    origin = _origin(a.origin)
    if a.backend == "sim" and origin is not None:
        raise ConfigError("--origin needs --backend mavlink or mavsdk")
    key_text = _key_text(a)
    if key_text is not None:
        key = _signing_key(key_text, a.backend)
    journal = getattr(a, "resume_journal", None)
    resumed = None
    if journal is not None:
        resumed = journal.resumed()
        journal.begin_run()
    elif a.journal:
        from skymason.mission.journal import Journal

        journal = Journal.create(a.journal, _redacted(getattr(a, "argv", ["run"])))
    stream = open(a.events, "a" if resumed is not None else "w", encoding="utf-8") if a.events else None
    log = EventLog(stream)
    try:
        if a.backend == "sim":
            if a.connect:
                raise ConfigError("--connect needs --backend mavlink or mavsdk")
            result = simulate(cfg, log=log, journal=journal, resumed=resumed)
        else:
            from skymason.mission.mavlink_backend import fly

            result = _run_stoppable(lambda stop: fly(cfg, a.connect, backend=a.backend, speedup=_speedup(a, 1.0),
                                                     log=log, signing_key=key, profile=_profile(a),
                                                     origin=origin, stop=stop, journal=journal, resumed=resumed))
    finally:
        if stream:
            stream.close()
        if journal is not None:
            journal.close()
    code = _report(result, a.json)
    if a.plot:
        from skymason.mission.plots import plot_mission
        from skymason.mission.runner import prepare

        out = plot_mission(result, prepare(cfg).structure, log.records, a.plot)
        print(f"mission picture -> {out}", file=sys.stderr if a.json else sys.stdout)
    return code


SIGNING_KEY_ENV = "SKYMASON_SIGNING_KEY"
"""An environment variable that gives the signing key instead of ``--signing-key`` (which
other users of the machine can read in the process list)."""


def _key_text(a: argparse.Namespace) -> str | None:
    return a.signing_key if a.signing_key is not None else (os.environ.get(SIGNING_KEY_ENV) or None)


def _signing_key(text: str, backend: str) -> bytes:
    """``--signing-key``'s 32-byte key (64 hex digits or a passphrase); refused where it cannot sign."""
    from skymason.vehicles.signing import SigningKeyError, parse_signing_key

    if backend == "sim":
        raise ConfigError("--signing-key needs --backend mavlink")
    if backend == "mavsdk":
        from skymason.vehicles.mavsdk_vehicle import SIGNING_UNSUPPORTED

        raise ConfigError(SIGNING_UNSUPPORTED)
    try:
        return parse_signing_key(text)
    except SigningKeyError as exc:
        raise ConfigError(f"--signing-key: {exc}") from None


def _load_structure(cfg: MissionConfig) -> None:
    """Read and check the structure (cached for the mission) before anything is opened or flown."""
    from skymason.mission.runner import prepare

    prepare(cfg)


def _run_stoppable(mission: Callable[[asyncio.Event], Awaitable[T]]) -> T:
    """Run a MAVLink mission; SIGINT/SIGTERM set its stop event: no more work, vehicles sent
    home, the event log flushed and the summary printed (a second signal aborts at once)."""

    async def main() -> T:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        installed = []
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, _on_signal, stop, loop, sig)
                installed.append(sig)
            except (NotImplementedError, RuntimeError, ValueError):
                pass
        try:
            return await mission(stop)
        finally:
            for sig in installed:
                loop.remove_signal_handler(sig)

    return asyncio.run(main())


def _on_signal(stop: asyncio.Event, loop: asyncio.AbstractEventLoop, sig: signal.Signals) -> None:
    if stop.is_set():  # the second one: stop waiting for the vehicles
        for t in asyncio.all_tasks(loop):
            t.cancel()
        return
    print(f"skymason: {sig.name}: stopping the mission, sending the vehicles home", file=sys.stderr)
    stop.set()


def _profile(a: argparse.Namespace) -> FlightProfile:
    for name, v in (("--gripper-offset", a.gripper_offset), ("--min-clearance", a.min_clearance)):
        if not (v == v and 0.0 <= v < 10.0):
            raise ConfigError(f"{name} must be 0..10 m, got {v}")
    return FlightProfile(grasp=a.grasp, gripper_offset_m=a.gripper_offset, min_clearance_m=a.min_clearance)


def _origin(text: str | None) -> GeoOrigin | None:
    if text is None:
        return None
    from skymason.vehicles.geo import GeoOrigin

    try:
        lat, lon, alt = (float(x) for x in text.split(","))
    except ValueError:
        raise ConfigError(f"--origin {short(text)}: expected LAT,LON,ALT, e.g. 47.397742,8.545594,488") from None
    problem = check_geo(lat, lon, alt)
    if problem is not None:
        raise ConfigError(f"--origin {short(text)}: {problem}")
    return GeoOrigin(lat, lon, alt)


def cmd_demo(a: argparse.Namespace) -> int:
    from skymason.mission.events import EventLog
    from skymason.mission.mavlink_backend import demo

    cfg = _config(a)
    cfg.validate()
    _load_structure(cfg)
    key_text = _key_text(a)
    key = None if key_text is None else _signing_key(key_text, a.backend)
    stream = open(a.events, "w", encoding="utf-8") if a.events else None
    try:
        result, _ = _run_stoppable(lambda stop: demo(
            cfg, backend=a.backend, speedup=_speedup(a, 20.0), autopilot=a.autopilot, log=EventLog(stream),
            packet_loss_pct=a.packet_loss, mock_profile=a.mock_profile, profile=_profile(a), stop=stop,
            signing_key=key))
    finally:
        if stream:
            stream.close()
    return _report(result, a.json)


def _report(result: MissionResult, as_json: bool) -> int:
    if as_json:
        print(json.dumps(result.summary()))
    else:
        print(format_summary(result))
    return 0 if result.complete else 1


def format_summary(result: MissionResult) -> str:
    s = result.summary()
    mk = "incomplete" if s["makespan_s"] is None else f"{s['makespan_s']:.1f} s"
    eff = "-" if s["efficiency"] is None else f"{100 * s['efficiency']:.0f}%"
    lines = [
        f"skymason: {s['structure']} with {s['uavs']} UAVs, {s['strategy']} (seed {s['seed']})",
        f"  global execution time  {mk}   ({s['end_reason']})",
        f"  lower bound            {s['lower_bound_s']:.1f} s   (this run's, in hindsight; efficiency {eff})",
        f"  expected lower bound   {s['expected_lower_bound_s']:.1f} s   (from the duration model)",
        f"  average active ratio   {100 * s['active_ratio']:.1f}%",
        f"  bricks placed          {s['placed']}/{s['bricks']}",
        f"  dropped bricks         {s['dropped_bricks']}",
        f"  re-allocations         {s['reallocations']}",
        *([f"  separation losses      {s['separation_losses']}   (closest: "
           f"{'-' if s.get('min_separation_m') is None else format(s['min_separation_m'], '.2f') + ' m'})"]
          if s.get("separation_losses") is not None else []),
        "",
        "  UAV  active s  waiting s  ratio  picks(fail)  places(fail)  dropped  state",
    ]
    for u in s["per_uav"]:
        ratio = "-" if u["active_ratio"] is None else f"{100 * u['active_ratio']:.0f}%"
        state = "lost" if u["lost"] else "home"
        lines.append(f"  {u['uav']:>3}  {u['active_s']:>8.1f}  {u['waiting_s']:>9.1f}  {ratio:>5}  "
                     f"{u['picks']:>5}({u['pick_fails']:>3})  {u['places']:>6}({u['place_fails']:>3})  {u['dropped']:>7}  {state}")
    return "\n".join(lines)


def cmd_graph(a: argparse.Namespace) -> int:
    from skymason.planner.assembly_graph import AssemblyGraph
    from skymason.planner.library import load_structure

    g = AssemblyGraph(load_structure(a.structure))
    if a.json:
        print(json.dumps(g.to_json()))
        return 0
    from skymason.mission.drawing import draw_graph

    out = a.out or f"{g.structure.name.replace(':', '_').replace(',', '_').replace('=', '')}-graph.png"
    draw_graph(g, out)
    print(f"{g.structure.name}: {len(g.structure.bricks)} bricks, {g.graph.number_of_edges()} edges -> {out}")
    return 0


def cmd_partition(a: argparse.Namespace) -> int:
    from skymason.planner.assembly_graph import AssemblyGraph
    from skymason.planner.durations import DurationModel
    from skymason.planner.library import load_structure
    from skymason.planner.partition import interdependencies, make_partition

    if not 1 <= a.uavs <= MAX_UAVS:
        raise ConfigError(f"--uavs: 1..{MAX_UAVS} UAVs (they are MAVLink system ids), got {a.uavs}")
    g = AssemblyGraph(load_structure(a.structure))
    model = DurationModel()
    p = make_partition(a.method, g, model, a.uavs, seed=a.seed, time_budget_s=a.budget,
                       clock=None if a.budget is None else time.perf_counter)
    rep = interdependencies(g, p, model)
    doc = {
        "structure": g.structure.name, "uavs": a.uavs, "method": p.method,
        "eq10": rep.eq10, "direct": rep.direct, "indirect": rep.indirect, "imbalance": round(rep.imbalance, 4),
        "per_uav": [{"uav": u, "bricks": sorted(p.bricks_of(u)), "eq10_term": rep.eq10_terms.get(u, 0),
                     "load_s": round(rep.loads_s.get(u, 0.0), 1)} for u in p.uavs],
    }
    if a.json:
        print(json.dumps(doc))
        return 0
    from skymason.mission.drawing import draw_graph

    out = a.out or f"{g.structure.name.replace(':', '_').replace(',', '_').replace('=', '')}-partition-{p.method}-{a.uavs}uavs.png"
    draw_graph(g, out, allocation=p.assignment, edges=False,
               title=f"{g.structure.name}: {p.method} partition for {a.uavs} UAVs, eq. 10 = {rep.eq10} "
                     f"(direct {rep.direct}, indirect {rep.indirect})")
    print(f"{g.structure.name}, {a.uavs} UAVs, {p.method} partition")
    print(f"  eq. 10 inter-dependencies {rep.eq10}   direct {rep.direct}   indirect {rep.indirect}   "
          f"load imbalance {rep.imbalance:.3f}")
    for u in doc["per_uav"]:
        print(f"  UAV {u['uav']}: {len(u['bricks']):>4} bricks, {u['load_s']:>7.1f} s of expected work, "
              f"eq. 10 term {u['eq10_term']}: {u['bricks'] if len(u['bricks']) <= 30 else str(u['bricks'][:30])[:-1] + ', ...]'}")
    print(f"  picture -> {out}")
    return 0


def _thresholds(text: str | None) -> tuple[float, ...]:
    if text is None:
        return tuple(float(t) for t in range(1, 11))
    try:
        out = tuple(float(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise ConfigError(f"bad --thresholds {text!r}: expected seconds, comma-separated, e.g. 1,2,5") from None
    if not out or not all(t >= 0 and t < float("inf") for t in out):
        raise ConfigError(f"bad --thresholds {text!r}: expected seconds >= 0, comma-separated, e.g. 1,2,5")
    return out


def cmd_faults(a: argparse.Namespace) -> int:
    from skymason.mission.faults import format_campaign, run_campaign

    if not 1 <= a.runs <= 1_000_000 or not 0 <= a.mock <= 10_000 or a.jobs < 0:
        raise ConfigError("--runs must be 1..1000000, --mock 0..10000, --jobs >= 0")
    t = run_campaign(a.runs, seed=a.seed, jobs=a.jobs or None, mock=a.mock, progress=not a.json and sys.stderr.isatty())
    print(json.dumps(t, indent=2) if a.json else format_campaign(t))
    bad = t["violations"] or t["stalls"] or t["crashes_of_our_code"]
    return 1 if bad else 0


def cmd_experiment(a: argparse.Namespace) -> int:
    if not 1 <= a.runs <= MAX_RUNS:
        raise ConfigError(f"--runs must be 1..{MAX_RUNS:,}, got {a.runs}")
    if not 0 <= a.jobs <= MAX_JOBS:
        raise ConfigError(f"--jobs must be 0..{MAX_JOBS} (0: all cores), got {a.jobs}")
    if a.uavs is not None and not 1 <= a.uavs <= MAX_UAVS:
        raise ConfigError(f"--uavs: 1..{MAX_UAVS} UAVs (they are MAVLink system ids), got {a.uavs}")
    if a.scheduler is not None and a.executor != "dask":
        raise ConfigError("--scheduler needs --executor dask")
    if a.name == "optimal":
        if a.executor != "local":
            raise ConfigError("--executor applies to table1, fig11 and partitions (optimal runs in this process)")
        return _cmd_optimal(a)
    if a.scheduler is not None and a.jobs:
        raise ConfigError("--jobs sizes the local cluster; with --scheduler the scheduler's workers run the missions")
    a.structure = a.structure or "icuas2020"
    a.uavs = a.uavs or 3
    if not 0.0 <= a.fail_prob < 1.0:
        raise ConfigError(f"failure probability must be in [0, 1), got {a.fail_prob}")
    thresholds = _thresholds(a.thresholds)
    if a.thresholds is not None and a.name != "fig11":
        raise ConfigError("--thresholds applies to fig11 only")
    from skymason.mission import experiments as ex

    kw = dict(uavs=a.uavs, runs=a.runs, fail_prob=a.fail_prob, preset=a.preset, progress=not a.json)
    executor = ex.open_executor(a.executor, a.jobs or None, a.scheduler)  # refuses here (dask missing, bad address)
    with executor as pool:  # one executor for every row of the experiment
        if a.name == "table1":
            exp = ex.run_table1(a.structure, pool=pool, **kw)
            text = ex.format_table(exp.rows)
        elif a.name == "fig11":
            exp = ex.run_fig11(a.structure, thresholds=thresholds, takeover=a.takeover, pool=pool, **kw)
            text = ex.format_rows(exp.rows, "threshold_s")
        else:
            exp = ex.run_partitions(a.structure, takeover=a.takeover, pool=pool, **kw)
            text = ex.format_rows(exp.rows, "partition")
    print(json.dumps(exp.rows) if a.json else text)
    written = []
    if a.name == "table1":
        written = ex.write_table1(exp, a.out or "results/table1")
    elif a.name == "fig11":
        written = ex.write_fig11(exp, a.out or "results/fig11")
    elif a.out:
        written = ex.write_rows(exp, a.out, "partition")
    if written:
        print(f"written: {', '.join(str(p) for p in written)}", file=sys.stderr if a.json else sys.stdout)
    return 0


def _cmd_optimal(a: argparse.Namespace) -> int:
    import math

    from skymason.mission.optimal_experiment import format_optimal, optimal_experiment

    if not (math.isfinite(a.time_limit) and a.time_limit > 0):
        raise ConfigError(f"--time-limit must be a positive number of seconds, got {a.time_limit}")
    structures = (a.structure,) if a.structure else ("icuas2020", "mbzirc2020")
    uavs = (a.uavs,) if a.uavs else (2, 3, 5)
    rows = optimal_experiment(structures, uavs, time_limit_s=a.time_limit, progress=not a.json)
    print(json.dumps(rows) if a.json else format_optimal(rows), end="" if not a.json else "\n")
    if a.out:
        from pathlib import Path

        out = Path(a.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "optimal.json").write_text(json.dumps(rows, indent=1) + "\n", encoding="utf-8")
        (out / "optimal.txt").write_text(format_optimal(rows), encoding="utf-8")
        print(f"written: {out / 'optimal.json'}, {out / 'optimal.txt'}", file=sys.stderr if a.json else sys.stdout)
    return 0


_REDACTED = "<redacted>"
_SECRET_OPTIONS = ("--signing-key",)


def _redacted(argv: Sequence[str]) -> list[str]:
    """``argv`` with the values of secret options (the signing key) blanked: what a journal keeps."""
    out: list[str] = []
    hide = False
    for x in argv:
        if hide:
            out.append(_REDACTED)
            hide = False
        elif x in _SECRET_OPTIONS:
            out.append(x)
            hide = True
        elif any(x.startswith(o + "=") for o in _SECRET_OPTIONS):
            out.append(x.split("=", 1)[0] + "=" + _REDACTED)
        else:
            out.append(x)
    return out


def _resumed_argv(argv: list[str]) -> tuple[list[str], object]:
    """``run --resume JOURNAL [--json] [--plot FILE] [--signing-key KEY]``: the journal's own
    command line (plus those), and the open journal. The journal never holds the signing key:
    a signed mission needs it given again."""
    from skymason.mission.journal import Journal

    r = argparse.ArgumentParser(prog="skymason run", add_help=False)
    r.add_argument("--resume", required=True)
    r.add_argument("--json", action="store_true")
    r.add_argument("--plot", default=None)
    r.add_argument("--signing-key", default=None)
    ra, rest = r.parse_known_args(argv[1:])
    if rest:
        raise ConfigError(f"--resume takes the mission's options from its journal; drop {' '.join(rest)}")
    journal = Journal.open(ra.resume)
    orig = [x for x in journal.argv() if x != "--json"]
    for opt in ("--plot", "--signing-key"):
        if opt in orig:
            i = orig.index(opt)
            del orig[i:i + 2]
    orig = [x for x in orig if not x.startswith("--signing-key=")]
    if "--signing-key" in journal.argv() or any(x.startswith("--signing-key=") for x in journal.argv()):
        if ra.signing_key is None:
            raise ConfigError(f"{ra.resume}: this mission was flown signed; give --signing-key again "
                              "(the journal does not keep it)")
    extra = (["--json"] if ra.json else []) + (["--plot", ra.plot] if ra.plot else [])
    extra += ["--signing-key", ra.signing_key] if ra.signing_key is not None else []
    return orig + extra, journal


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["mock-autopilot"]:  # hand the whole command line to the mock's own parser
        from skymason.mock_autopilot.cli import main as mock_main

        return mock_main(argv[1:], prog="skymason mock-autopilot")
    bad = dashdash_value(argv)
    if bad is not None:
        _say(f"{bad.split('=', 1)[0]}: '--' is not a value (give the option a value, or leave it out)")
        return 2
    resume_journal = None
    if argv[:1] == ["run"] and any(x == "--resume" or x.startswith("--resume=") for x in argv):
        try:
            argv, resume_journal = _resumed_argv(argv)
        except SkymasonError as exc:
            print(f"skymason: error: {exc}", file=sys.stderr)
            return 2
    pre = _OneLineParser(prog="skymason", add_help=False)
    pre.add_argument("--preset", choices=sorted(PRESETS), default=None)
    known, _ = pre.parse_known_args(argv)
    parser = build_parser(known.preset)
    args = parser.parse_args(argv)
    args.argv = list(argv)
    args.resume_journal = resume_journal
    try:
        _check_file_options(args)
        return int(args.func(args) or 0)
    except (SkymasonError, MockAutopilotError) as exc:
        _say(exc)
        return 2
    except OSError as exc:
        if isinstance(exc, BrokenPipeError):  # e.g. `skymason partition | head`
            sys.stderr.close()
            return 0
        _say(f"{str(exc.filename) + ': ' if exc.filename else ''}{exc.strerror or exc}")
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())

"""The ``skymason`` command line's options and parser: the mission options every flying
command shares, presets as option defaults, and the subcommands (dispatched by
:mod:`skymason.mission.cli`). One-line errors, no tracebacks."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import NoReturn

from skymason.planner.heuristics import heuristic_names
from skymason.planner.limits import short
from skymason._version import __version__
from skymason.mission.config import PRESETS, ConfigError, MissionConfig, parse_crash, parse_outage, preset

__all__ = ["build_parser"]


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
        if v is not None and (name != "out" or picture):  # said now, not after the flight (experiment --out: a directory)
            _check_writable(name, Path(v))


def _check_writable(name: str, p: Path) -> None:
    """``--name p`` can be written: its directory exists and takes files, and it is no directory itself."""
    import os

    where = p.parent if str(p.parent) else Path(".")
    if p.is_dir():
        raise ConfigError(f"--{name} {short(str(p))}: is a directory; give a file name")
    if not where.is_dir():
        raise ConfigError(f"--{name} {short(str(p))}: no directory {short(str(where))} to write it in")
    if not os.access(where, os.W_OK | os.X_OK) or (p.exists() and not os.access(p, os.W_OK)):
        raise ConfigError(f"--{name} {short(str(p))}: not writable here")


_PRESET_OPTIONS = {"heuristic": "heuristic", "risky": "risky", "fault_margin_s": "fault_margin",
                   "link_timeout_s": "link_timeout", "threshold_s": "threshold", "policy": "policy", "takeover": "takeover",
                   "progress_reports": "progress_reports", "wake_on_change": "wake_on_change", "deconflict": "deconflict"}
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
                        "no fault margin, failures noticed only through completion beliefs, uniform policy, no "
                        "deconfliction: the paper's experiments ignore collisions)")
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
    p.add_argument("--profile", default=None, metavar="FILE",
                   help="a duration profile from 'skymason calibrate': the planner's beliefs and the simulator's "
                        "durations come from that vehicle's measured flights (instead of --speed, --pick-s, --place-s)")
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
    p.add_argument("--deconflict", action=argparse.BooleanOptionalAction, default=True,
                   help="keep the UAVs apart (default: on; --preset paper: off): a pick pad and a holding point per "
                        "UAV, and every flight a route granted only clear of the airspace every other UAV holds "
                        "(centralized: wall visits queued in turn; communication-less: lanes and turns); "
                        "simulated and MAVLink vehicles alike. --no-deconflict: UAVs fly straight through each "
                        "other's air, as in the paper's experiments (the summary counts the separation losses)")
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
    cfg = MissionConfig(**kw)
    if getattr(a, "profile", None) is not None:
        from skymason.mission.duration_profile import load_profile

        cfg = load_profile(a.profile).apply(cfg)
    return cfg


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
    run.add_argument("--allow-readdress", action="store_true",
                     help="pymavlink backend without signing: let a vehicle's address change once the address it was "
                          "first heard from has been silent for 3 s (a vehicle restarted onto a new port, e.g. SITL "
                          "restarted); by default packets with its system id from any other address are refused, so "
                          "that no other local process can take the vehicle (signed links follow authentic packets "
                          "anyway; MAVSDK follows any address)")
    run.add_argument("--origin", metavar="LAT,LON,ALT", default=None,
                     help="MAVLink vehicles: the site origin (the structure's local NED origin) in degrees and metres "
                          "AMSL; every vehicle flies in this one frame (default: the structure file's origin, else UAV "
                          "1's home position)")
    run.add_argument("--site", metavar="URL", default=None,
                     help="MAVLink vehicles: read the site observation and (--grasp sensor) each UAV's grasp sensor "
                          "from a site process ('skymason site'), e.g. udpin:127.0.0.1:PORT for a site run with "
                          "--serve udpout:127.0.0.1:PORT")
    run.set_defaults(**_preset_defaults(preset_name))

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
    demo.set_defaults(speedup_default=20.0, **_preset_defaults(preset_name))

    from skymason.mission.sitl import add_parser as add_sitl_parser

    add_sitl_parser(sub, _add_mission_options)
    from skymason.mission.calibrate import add_calibrate_parser

    add_calibrate_parser(sub)
    from skymason.worksite.cli import add_site_parser

    add_site_parser(sub, _add_mission_options)

    sub.add_parser("mock-autopilot", help="run the SITL-style mock autopilot fleet (skymason mock-autopilot --help)",
                   add_help=False)

    graph = sub.add_parser("graph", help="print or draw a structure's assembly graph")
    graph.add_argument("--structure", default="icuas2020")
    graph.add_argument("--json", action="store_true", help='print {"bricks": [...], "edges": [[i, j], ...]}')
    graph.add_argument("--out", default=None, metavar="PNG", help="picture file (default: <structure>-graph.png)")
    graph.set_defaults()

    part = sub.add_parser("partition", help="the offline partition of the communication-less strategy (Fig. 7)")
    part.add_argument("--structure", default="icuas2020")
    part.add_argument("--uavs", type=int, default=3)
    part.add_argument("--method", default="metis", help=f"{', '.join(_partition_names())} (default: metis)")
    part.add_argument("--seed", type=int, default=0)
    part.add_argument("--budget", type=float, default=None, metavar="S",
                      help="wall-clock seconds the metis search may take (default: no time limit, same result everywhere)")
    part.add_argument("--json", action="store_true", help="print the partition and its inter-dependencies as JSON")
    part.add_argument("--out", default=None, metavar="PNG", help="picture file (default: <structure>-partition.png)")
    part.set_defaults()

    faults = sub.add_parser("faults", help="a seeded campaign of missions under faults, kills and resumes, checked "
                                           "for broken invariants, stalls and crashes")
    faults.add_argument("--runs", type=int, default=1000, metavar="N", help="simulated scenarios (default: 1000)")
    faults.add_argument("--mock", type=int, default=0, metavar="M",
                        help="scenarios flown over MAVLink on the mock autopilot, with packet loss (default: 0)")
    faults.add_argument("--seed", type=int, default=0, help="campaign seed (default: 0)")
    faults.add_argument("--jobs", type=int, default=0, metavar="J", help="worker processes (default: every core)")
    faults.add_argument("--json", action="store_true", help="print the tally as one JSON object")
    faults.set_defaults()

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
    exp.add_argument("--deconflict", nargs="?", const="gated", default=None, metavar="MODEL",
                     choices=["off", "gated", "gated+least", "gated+full", "place", "place+least", "place+full"],
                     help="optimal: every strategy flies deconflicted, and CP-SAT keeps the exclusive stretches at "
                          "slots closer than the separation apart: gated (the default MODEL: the flight from the safe "
                          "point and the place), place (the place only), +least / +full (and a clearance between "
                          "them: the least flight out of the other's volume / a whole separation distance); off: "
                          "neither (default: as missions are, deconflicted or not)")
    exp.add_argument("--runs", type=int, default=100, help="missions per row, seeds 0..RUNS-1 (default: 100)")
    exp.add_argument("--fail-prob", type=float, default=0.25)
    exp.add_argument("--profile", default=None, metavar="FILE",
                     help="table1/fig11/partitions: every mission's durations from this 'skymason calibrate' profile")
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
    exp.set_defaults()
    return parser


def _add_backend_options(p: argparse.ArgumentParser, default: str) -> None:
    choices = ["sim", "mavlink", "mavsdk"] if default == "sim" else ["mavlink", "mavsdk"]
    p.add_argument("--backend", choices=choices, default=default,
                   help=f"vehicles: sim (in-process, virtual time), mavlink (pymavlink), mavsdk (default: {default})")
    p.add_argument("--grasp", choices=["ack", "sensor", "unconfirmed"], default="ack",
                   help="MAVLink vehicles: what tells a grasp or release worked: ack (the DO_GRIPPER ACK of an "
                        "autopilot that reports grasps, skymason's mock; on any other one a warning, and every placement "
                        "counts as unconfirmed), sensor (a grasp sensor's NAMED_VALUE_INT GRASP; a real autopilot's ACK "
                        "only says the actuator moved), unconfirmed (trust the actuator) (default: ack)")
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

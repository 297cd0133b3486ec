"""The ``skymason`` command line.

``skymason run``      fly a mission (simulated by default) and report its metrics;
``skymason graph``    print or draw a structure's assembly graph;
``skymason experiment table1``  reproduce the paper's Table I by Monte Carlo;
``skymason sitl``     start ArduCopter SITL instances laid out for a mission (:mod:`skymason.mission.sitl`).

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
from typing import TYPE_CHECKING, TypeVar

from skymason.mock_autopilot.errors import MockAutopilotError
from skymason.planner.errors import SkymasonError
from skymason.planner.limits import MAX_JOBS, MAX_RUNS, MAX_UAVS, check_geo, dashdash_value, short
from skymason.mission.config import PRESETS, ConfigError, MissionConfig
from skymason.mission.metrics import MissionResult
from skymason.vehicles.flight_profile import FlightProfile
from skymason.mission.cli_options import (
    _check_file_options, _config, _OneLineParser, _say, _speedup, build_parser,
)

if TYPE_CHECKING:
    from skymason.mission.journal import Journal
    from skymason.mission.virtual_time import VirtualTimeLoop
    from skymason.vehicles.geo import GeoOrigin

__all__ = ["main", "build_parser"]

T = TypeVar("T")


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
        from skymason.mission.runner import prepare

        try:  # the journal checked against the mission's structure and UAVs before anything flies
            resumed = journal.resumed(prepare(cfg).graph, cfg.uavs)
            journal.begin_run()
        except BaseException:
            journal.close()
            raise
    elif a.journal:
        from skymason.mission.journal import Journal

        journal = Journal.create(a.journal, _redacted(getattr(a, "argv", ["run"])))
    stream = open(a.events, "a" if resumed is not None else "w", encoding="utf-8") if a.events else None
    log = EventLog(stream)
    try:
        if a.backend == "sim":
            if a.connect:
                raise ConfigError("--connect needs --backend mavlink or mavsdk")
            if a.site:
                raise ConfigError("--site needs --backend mavlink or mavsdk (the simulation's site is in-process)")
            result = _simulate_stoppable(lambda loop, stop: simulate(cfg, loop=loop, log=log, journal=journal,
                                                                     resumed=resumed, stop=stop))
        else:
            from skymason.mission.mavlink_backend import fly

            result = _summarized_setup(a, lambda: _run_stoppable(lambda stop: fly(
                cfg, a.connect, backend=a.backend, speedup=_speedup(a, 1.0), log=log, signing_key=key,
                profile=_profile(a), origin=origin, stop=stop, journal=journal, resumed=resumed,
                allow_readdress=a.allow_readdress, site=a.site)))
    finally:
        if stream:
            stream.close()
        if journal is not None:
            journal.close()
    code = _report(result, a.json)
    if result.extra.get("uncertain_bricks"):
        _say_warning(f"brick(s) {', '.join(map(str, result.extra['uncertain_bricks']))} were being released when the "
                     "mission's process died or the mission ended, and nothing observed the site: counted as not "
                     "placed; check the wall")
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


def _summarized_setup(a: argparse.Namespace, mission: Callable[[], T]) -> T:
    """Run ``mission``; a start-up that failed still prints its summary (nothing flown, who
    was sent home) before its one-line error."""
    from skymason.mission.mavlink_backend import MissionSetupError

    try:
        return mission()
    except MissionSetupError as exc:
        if exc.result is not None:
            _report(exc.result, a.json)
        raise


def _say_warning(text: str) -> None:
    print(f"skymason: warning: {text}", file=sys.stderr)


def _simulate_stoppable(mission: Callable[[VirtualTimeLoop, asyncio.Event], T]) -> T:
    """Run a simulated mission (``mission(loop, stop)``) on a virtual-time loop of its own.
    SIGINT/SIGTERM set its stop event: the loop's selector wakes on the signal between two
    steps of virtual time, and the mission ends ``stopped`` with its event log and journal
    written and the summary printed, as a stopped MAVLink mission does. A second signal aborts."""
    from skymason.mission.virtual_time import VirtualTimeLoop

    loop = VirtualTimeLoop()
    stop = asyncio.Event()

    def on_signal(sig: signal.Signals) -> None:
        if stop.is_set():
            raise KeyboardInterrupt
        print(f"skymason: {sig.name}: stopping the simulated mission", file=sys.stderr)
        stop.set()

    installed = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            loop.add_signal_handler(sig, on_signal, sig)
            installed.append(sig)
        except (NotImplementedError, RuntimeError, ValueError):  # not the main thread, or no signals
            pass
    try:
        return mission(loop, stop)
    finally:
        for sig in installed:
            loop.remove_signal_handler(sig)
        pending = asyncio.all_tasks(loop)
        for t in pending:
            t.cancel()
        if pending:
            loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
        loop.close()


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
        result, _ = _summarized_setup(a, lambda: _run_stoppable(lambda stop: demo(
            cfg, backend=a.backend, speedup=_speedup(a, 20.0), autopilot=a.autopilot, log=EventLog(stream),
            packet_loss_pct=a.packet_loss, mock_profile=a.mock_profile, profile=_profile(a), stop=stop,
            signing_key=key)))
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
    from skymason.mission.metrics import CONFIRMATION_LABELS

    how = ", ".join(f"{n} {CONFIRMATION_LABELS.get(k, k)}" for k, n in s["confirmations"].items())
    unconfirmed = s["unconfirmed_placements"]
    lines = [
        f"skymason: {s['structure']} with {s['uavs']} UAVs, {s['strategy']} (seed {s['seed']})",
        f"  global execution time  {mk}   ({s['completion']})",
        *([f"  WARNING: {unconfirmed} placement{'s' if unconfirmed != 1 else ''} confirmed by nothing but a gripper ACK "
           "that says only that the actuator moved (UAV(s) "
           f"{', '.join(str(u) for u in sorted({p['uav'] for p in s['placements'] if p['confirmed_by'] == 'ack_only'}))}"
           "): the wall may not be there; use --grasp sensor or --confirm-place"] if unconfirmed else []),
        *([f"  separation losses      {s['separation_losses']}   (closest: "
           f"{'-' if s.get('min_separation_m') is None else format(s['min_separation_m'], '.2f') + ' m'}"
           f"{'' if s.get('deconflicted', True) else '; not deconflicted: --no-deconflict or --preset paper'})"]
          if s.get("separation_losses") is not None else []),
        f"  lower bound            {s['lower_bound_s']:.1f} s   (this run's, in hindsight; efficiency {eff})",
        f"  expected lower bound   {s['expected_lower_bound_s']:.1f} s   (from the duration model)",
        f"  average active ratio   {100 * s['active_ratio']:.1f}%",
        f"  bricks placed          {s['placed']}/{s['bricks']}",
        *([f"  placed, confirmed by   {how}"] if how else []),
        f"  dropped bricks         {s['dropped_bricks']}",
        f"  re-allocations         {s['reallocations']}",
        *([f"  sent home at the end   UAV {', '.join(map(str, s['brought_down']))}   (the mission ended with them out)"]
          if s.get("brought_down") else []),
        "",
        "  UAV  active s  waiting s  ratio  picks(fail)  places(fail)  dropped  state",
    ]
    for u in s["per_uav"]:
        ratio = "-" if u["active_ratio"] is None else f"{100 * u['active_ratio']:.0f}%"
        down = u["uav"] in (s.get("brought_down") or ())
        state = "lost" if u["lost"] else ("home" if u.get("landed", True) else "sent home" if down else "out")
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
    bad = (t["violations"] or t["stalls"] or t["crashes_of_our_code"] or t.get("left_airborne")
           or t.get("spoilt_journals_taken") or t.get("journal_vs_site"))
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
    if a.profile is not None:
        from skymason.mission.duration_profile import load_profile

        kw["profile"] = load_profile(a.profile)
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
    rows = optimal_experiment(structures, uavs, time_limit_s=a.time_limit, progress=not a.json, deconflict=a.deconflict)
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
    try:
        return _resumed_options(ra, journal), journal
    except BaseException:
        journal.close()
        raise


def _resumed_options(ra: argparse.Namespace, journal: Journal) -> list[str]:
    """The journal's command line without what ``--resume`` gives anew (``--json``,
    ``--plot``, the signing key), plus what it gives."""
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
    return orig + extra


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
        return int(COMMANDS[args.command](args) or 0)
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


def cmd_calibrate(a: argparse.Namespace) -> int:
    from pathlib import Path

    from skymason.mission.calibrate import cmd_calibrate as run
    from skymason.mission.cli_options import _check_writable, _speedup

    origin = _origin(a.origin)
    if a.out.strip() and "\0" not in a.out:
        _check_writable("out", Path(a.out))
    return run(a, origin, _speedup(a, 1.0))


def cmd_site(a: argparse.Namespace) -> int:
    from skymason.worksite.cli import cmd_site as run

    return run(_config(a), a, _origin(a.origin))


def cmd_sitl(a: argparse.Namespace) -> int:
    from skymason.mission.sitl import run_cli

    return run_cli(_config(a), a, _origin(a.origin))


COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {
    "run": cmd_run, "demo": cmd_demo, "graph": cmd_graph, "partition": cmd_partition, "faults": cmd_faults,
    "experiment": cmd_experiment, "sitl": cmd_sitl, "calibrate": cmd_calibrate,
    "site": cmd_site,
}
"""Subcommand -> its implementation (the parser is :func:`build_parser`)."""

if __name__ == "__main__":
    sys.exit(main())

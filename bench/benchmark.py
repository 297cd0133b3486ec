"""skymason benchmarks: prints its figures, asserts nothing.

    .venv/bin/python bench/benchmark.py            # everything
    .venv/bin/python bench/benchmark.py missions   # one section: missions, decisions

Sections:

missions   missions per second of the full mission code (planner, robots, simulated
           vehicles, event log) on virtual time: icuas2020, 3 UAVs, p = 0.25, the default
           strategy (centralized, h4 + risky); in one process and in one worker process per core.
decisions  the centralized planner's decision latency (one TaskRequest -> reply, measured
           inside full virtual-time missions, default strategy) on generated walls of ~1,000
           and ~10,000 bricks with 10 and 100 UAVs: median and p99.
decentralized  missions per second of the communication-less strategy, and the Fig. 11
           threshold trade-off (thresholds 1..10 s: makespan, active ratio, re-allocations,
           dropped bricks), with the paper's takeover rule and with skymason's.
mavlink    a full mission on 10 mock vehicles (mbzirc2020) over UDP with the pymavlink
           backend in one process: real-time factor, CPU load, CPU s per vehicle-minute.
scale      whole-mission wall time (loading the structure, its graph and partition included)
           on generated walls of ~1,000 and ~10,000 bricks (``--scale-max 100k``: and ~100,000)
           with 3, 10 and 100 UAVs, both strategies, each run in a fresh process (peak memory
           measured per run); the fitted growth exponent of time with the bricks.

Figures are medians over repeats measured in this one run, on this machine.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mission.config import MissionConfig  # noqa: E402
from mission.events import EventLog  # noqa: E402
from mission.experiments import run_many  # noqa: E402
from mission.runner import simulate  # noqa: E402
from mission.virtual_time import VirtualTimeLoop  # noqa: E402

WALL_1K = "gen:segments=10,layers=13,length=6,seed=1"
WALL_10K = "gen:segments=64,layers=20,length=6,seed=1"
WALL_100K = "gen:segments=630,layers=20,length=6,seed=1"  # 99,626 bricks (the limit is 100,000)
SCALE_WALLS = {"1k": WALL_1K, "10k": WALL_10K, "100k": WALL_100K}


def _rates_one_process(cfgs: list[MissionConfig], repeats: int = 3) -> list[float]:
    """Missions per second, ``repeats`` times, all on one virtual-time loop in this process."""
    simulate(cfgs[0])  # warm the caches: structure, graph, offline partition
    rates = []
    loop = VirtualTimeLoop()
    try:
        for _ in range(repeats):
            t = time.perf_counter()
            for c in cfgs:
                simulate(c, loop=loop)
            rates.append(len(cfgs) / (time.perf_counter() - t))
    finally:
        loop.close()
    return rates


def bench_missions(quick: bool) -> None:
    n = 100 if quick else 400
    cfgs = [MissionConfig(seed=s, watch_separation=False) for s in range(n)]
    rates = _rates_one_process(cfgs)
    jobs = os.cpu_count() or 1
    par = []
    for rep in range(3):
        t = time.perf_counter()
        run_many(cfgs * 2, jobs=jobs)
        par.append(2 * n / (time.perf_counter() - t))
    watched = _rates_one_process([MissionConfig(seed=s, watch_separation=True) for s in range(n)])
    r = simulate(cfgs[0])
    print(f"missions: icuas2020, 3 UAVs, p=0.25, {cfgs[0].heuristic}+risky, ~{r.makespan_s:.0f} s of mission time each "
          "(as experiments run them: separation not watched)")
    print(f"  1 process : median {statistics.median(rates):7.1f} missions/s  (runs: {', '.join(f'{x:.0f}' for x in rates)})")
    print(f"  {jobs} processes: median {statistics.median(par):7.1f} missions/s  (runs: {', '.join(f'{x:.0f}' for x in par)})")
    print(f"  virtual-time speed-up over real time: {statistics.median(rates) * r.makespan_s:,.0f}x (1 process)")
    print(f"  watching separation (skymason run's default): median {statistics.median(watched):7.1f} missions/s, 1 process")


def _timed_decisions(spec: str, uavs: int) -> tuple[list[float], float, int]:
    import planner.centralized as pc
    from planner.messages import TaskRequest

    samples: list[float] = []
    orig = pc.CentralizedPlanner.handle

    def handle(self, msg, now):  # type: ignore[no-untyped-def]
        if type(msg) is TaskRequest:
            t = time.perf_counter_ns()
            r = orig(self, msg, now)
            samples.append((time.perf_counter_ns() - t) / 1e3)
            return r
        return orig(self, msg, now)

    pc.CentralizedPlanner.handle = handle  # type: ignore[method-assign]
    try:
        t = time.perf_counter()
        r = simulate(MissionConfig(structure=spec, uavs=uavs, seed=1), log=EventLog())
        wall = time.perf_counter() - t
    finally:
        pc.CentralizedPlanner.handle = orig  # type: ignore[method-assign]
    assert r.complete, r.end_reason
    return samples, wall, r.bricks


def bench_decisions(quick: bool) -> None:
    print("decisions: centralized planner, one TaskRequest -> reply (microseconds), inside full missions")
    walls = [WALL_1K] if quick else [WALL_1K, WALL_10K]
    for spec in walls:
        for uavs in (10, 100):
            s, wall, bricks = _timed_decisions(spec, uavs)
            s.sort()
            p99 = s[min(len(s) - 1, int(0.99 * len(s)))]
            print(f"  {bricks:>6} bricks, {uavs:>3} UAVs: median {statistics.median(s):7.1f} us   p99 {p99:8.1f} us   "
                  f"max {s[-1]:8.1f} us   ({len(s)} decisions; whole mission simulated in {wall:.1f} s)")


def bench_decentralized(quick: bool) -> None:
    from mission.experiments import fig11, format_rows

    n = 100 if quick else 400
    rates = _rates_one_process([MissionConfig(strategy="decentralized", seed=s) for s in range(n)])
    print("decentralized: communication-less strategy, icuas2020, 3 UAVs, p=0.25, metis partition, uniform policy, threshold 5 s")
    print(f"  1 process : median {statistics.median(rates):7.1f} missions/s  (runs: {', '.join(f'{x:.0f}' for x in rates)})")
    runs = 30 if quick else 100
    for takeover in ("threshold", "progress"):
        print(f"  Fig. 11 trade-off, takeover={takeover}, {runs} missions per threshold (seeds 0..{runs - 1}), all UAVs healthy:")
        rows = fig11(runs=runs, takeover=takeover)
        print("    " + format_rows(rows, "threshold_s").replace("\n", "\n    "))


def bench_mavlink(quick: bool) -> None:
    import asyncio

    from mission.mavlink_backend import demo

    n = 10
    print(f"mavlink: full mission, mbzirc2020, {n} mock vehicles over UDP loopback, pymavlink backend; "
          "mock fleet and mission in one process")
    print("  (a mission clock at speedup K is K x real time by construction; what shows whether the process keeps up is\n"
          "   its CPU load and whether the mission time stays that of the slowest run)")
    base = None
    seeds = (1,) if quick else (1, 2, 3)
    for speedup in ((20.0,) if quick else (10.0, 20.0, 40.0)):
        spans, walls, cpus = [], [], []
        for seed in seeds:
            cpu0, t0 = time.process_time(), time.perf_counter()
            r, mock = asyncio.run(demo(MissionConfig(structure="mbzirc2020", uavs=n, seed=seed), speedup=speedup))
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - cpu0)
            assert r.complete, r.end_reason
            spans.append(r.makespan_s)
        span, wall, cpu = statistics.median(spans), statistics.median(walls), statistics.median(cpus)
        base = base or span
        sim_s = wall * speedup  # connect and take-off included
        print(f"  speedup {speedup:>3.0f}x: median mission {span:6.1f} s ({span / base:4.2f} of the first row) "
              f"in {wall:4.1f} s wall (take-off included) = {span / wall:5.1f}x real time; CPU load "
              f"{100 * cpu / wall:3.0f}% of one core, {cpu / (n * sim_s / 60.0):.4f} CPU s per simulated vehicle-minute "
              f"[{len(seeds)} seeds]")


_SCALE_RUN = """
import json, sys, time
t = time.perf_counter()
from mission.config import MissionConfig
from mission.runner import simulate
r = simulate(MissionConfig(structure=sys.argv[1], uavs=int(sys.argv[2]), strategy=sys.argv[3], seed=int(sys.argv[4]),
                           watch_separation=False))
print(json.dumps({"wall_s": time.perf_counter() - t, "bricks": r.bricks, "complete": r.complete,
                  "makespan_s": r.makespan_s}))
"""


def _scale_run(spec: str, uavs: int, strategy: str, seed: int) -> dict:
    """One whole mission in a fresh process (as ``skymason run`` would do it, interpreter start
    and imports aside): its wall time and the process's peak memory."""
    import json
    import subprocess

    p = subprocess.Popen([sys.executable, "-c", _SCALE_RUN, spec, str(uavs), strategy, str(seed)],
                         stdout=subprocess.PIPE, cwd=Path(__file__).resolve().parents[1], text=True)
    out = p.stdout.read() if p.stdout else ""
    _, status, usage = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    if p.returncode:
        raise RuntimeError(f"scale run {spec} {uavs} {strategy} failed ({p.returncode})")
    r = json.loads(out.strip().splitlines()[-1])
    r["peak_mb"] = usage.ru_maxrss / 1024.0  # kilobytes on Linux
    return r


def _growth(points: list[tuple[int, float]]) -> float | None:
    """The least-squares slope of log(time) on log(bricks)."""
    import math

    if len(points) < 2:
        return None
    xs = [math.log(b) for b, _ in points]
    ys = [math.log(t) for _, t in points]
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sum((x - mx) ** 2 for x in xs)


SCALE_MAX = "10k"


def bench_scale(quick: bool) -> None:
    sizes = list(SCALE_WALLS)[: list(SCALE_WALLS).index(SCALE_MAX) + 1]
    repeats = {"1k": 1 if quick else 3, "10k": 1 if quick else 3, "100k": 1}
    fleets = (3, 10, 100)
    print(f"scale: whole-mission wall time, generated walls, p=0.25, default strategies, separation not watched; "
          f"each run in a fresh process; medians of {', '.join(f'{repeats[z]} ({z})' for z in sizes)} seeds")
    results: dict[tuple[str, int, str], tuple[int, float, float]] = {}
    for strategy in ("centralized", "decentralized"):
        for size in sizes:
            for uavs in fleets:
                runs = [_scale_run(SCALE_WALLS[size], uavs, strategy, seed) for seed in range(1, repeats[size] + 1)]
                assert all(r["complete"] for r in runs), (size, uavs, strategy)
                wall = statistics.median(r["wall_s"] for r in runs)
                peak = max(r["peak_mb"] for r in runs)
                results[strategy, uavs, size] = (runs[0]["bricks"], wall, peak)
                each = ", ".join(f"{r['wall_s']:.2f}" for r in runs)
                span = statistics.median(r["makespan_s"] for r in runs)
                print(f"  {strategy:>13} {runs[0]['bricks']:>7,} bricks {uavs:>4} UAVs: {wall:7.2f} s  "
                      f"(runs: {each}; peak {peak:,.0f} MB; makespan {span:,.0f} s)", flush=True)
    print("  growth exponent of wall time with bricks (least squares over "
          f"{', '.join(sizes)}; goal <= 1.1), and 100 UAVs / 10 UAVs (goal <= 1):")
    for strategy in ("centralized", "decentralized"):
        for uavs in fleets:
            g = _growth([(results[strategy, uavs, z][0], results[strategy, uavs, z][1]) for z in sizes])
            ratios = " ".join(f"{z} {results[strategy, 100, z][1] / results[strategy, 10, z][1]:.2f}" for z in sizes)
            print(f"    {strategy:>13} {uavs:>4} UAVs: exponent {'-' if g is None else f'{g:.2f}'}"
                  + (f"   (100/10 UAVs: {ratios})" if uavs == 100 else ""))


SECTIONS = {"missions": bench_missions, "decisions": bench_decisions, "decentralized": bench_decentralized,
            "mavlink": bench_mavlink, "scale": bench_scale}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sections", nargs="*", metavar="SECTION", help=f"sections to run: {', '.join(SECTIONS)} (default: all)")
    ap.add_argument("--quick", action="store_true", help="smaller sizes, for a smoke run")
    ap.add_argument("--scale-max", choices=list(SCALE_WALLS), default=SCALE_MAX,
                    help=f"largest wall of the scale section (default {SCALE_MAX}; 100k takes minutes)")
    a = ap.parse_args()
    globals()["SCALE_MAX"] = a.scale_max
    print(f"skymason benchmark on {platform.machine()} {platform.python_implementation()} {platform.python_version()}, "
          f"{os.cpu_count()} cores")
    unknown = set(a.sections) - set(SECTIONS)
    if unknown:
        ap.error(f"unknown section(s) {sorted(unknown)}; choose from {', '.join(SECTIONS)}")
    for name in a.sections or SECTIONS:
        SECTIONS[name](a.quick)


if __name__ == "__main__":
    main()

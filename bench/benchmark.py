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


SECTIONS = {"missions": bench_missions, "decisions": bench_decisions, "decentralized": bench_decentralized,
            "mavlink": bench_mavlink}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sections", nargs="*", metavar="SECTION", help=f"sections to run: {', '.join(SECTIONS)} (default: all)")
    ap.add_argument("--quick", action="store_true", help="smaller sizes, for a smoke run")
    a = ap.parse_args()
    print(f"skymason benchmark on {platform.machine()} {platform.python_implementation()} {platform.python_version()}, "
          f"{os.cpu_count()} cores")
    unknown = set(a.sections) - set(SECTIONS)
    if unknown:
        ap.error(f"unknown section(s) {sorted(unknown)}; choose from {', '.join(SECTIONS)}")
    for name in a.sections or SECTIONS:
        SECTIONS[name](a.quick)


if __name__ == "__main__":
    main()

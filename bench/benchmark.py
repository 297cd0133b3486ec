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
mavlink    mock fleet and mission over UDP with the pymavlink backend in one process: a full
           mission on 10 mock vehicles (mbzirc2020) at 10/20/40x, and a fleet sweep at 10x
           (``--fleets 10,20,...``; default 10..50, and 60 if 50 keeps up) on a generated wall,
           missions capped at 240 s: achieved real-time factor, CPU, the mock's and the
           mission's lateness, whether each kept up, the largest fleet that kept up.
scale      whole-mission wall time (loading the structure, its graph and partition included)
           on generated walls of ~1,000 and ~10,000 bricks (``--scale-max 100k``: and ~100,000)
           with 3, 10 and 100 UAVs, both strategies, each run in a fresh process (peak memory
           measured per run); the fitted growth exponent of time with the bricks.
partition  the communication-less strategy's offline partition alone (metis) on the same
           walls with 3, 10 and 100 UAVs: time and eq. 10 without a time budget (the
           deterministic, work-bounded search), its growth exponents with the bricks and with
           the UAVs, and what time budgets of 0, 0.25 and 1 s give (time taken, eq. 10).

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

from skymason.mission.config import MissionConfig  # noqa: E402
from skymason.mission.events import EventLog  # noqa: E402
from skymason.mission.experiments import run_many  # noqa: E402
from skymason.mission.runner import simulate  # noqa: E402
from skymason.mission.virtual_time import VirtualTimeLoop  # noqa: E402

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
    for _ in range(3):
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
    import skymason.planner.centralized as pc
    from skymason.planner.messages import TaskRequest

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
    from skymason.mission.experiments import fig11, format_rows

    n = 100 if quick else 400
    rates = _rates_one_process([MissionConfig(strategy="decentralized", seed=s) for s in range(n)])
    print("decentralized: communication-less strategy, icuas2020, 3 UAVs, p=0.25, metis partition, uniform policy, threshold 5 s")
    print(f"  1 process : median {statistics.median(rates):7.1f} missions/s  (runs: {', '.join(f'{x:.0f}' for x in rates)})")
    runs = 30 if quick else 100
    for takeover in ("threshold", "progress"):
        print(f"  Fig. 11 trade-off, takeover={takeover}, {runs} missions per threshold (seeds 0..{runs - 1}), all UAVs healthy:")
        rows = fig11(runs=runs, takeover=takeover)
        print("    " + format_rows(rows, "threshold_s").replace("\n", "\n    "))


KEEP_UP_FACTOR = 0.9  # achieved / requested real-time factor
KEEP_UP_LATE_P99_S = 0.5  # mission seconds (five periods of the 10 Hz position stream): age, tick and timer p99
KEEP_UP_AGE_GROWTH_S = 0.1  # mission seconds: last-quarter median age over the first quarter's
PROBE_STEP_S = 0.1  # mission seconds: the mission-timer probe's period
SWEEP_WALL = "gen:segments=20,layers=3,length=6,seed=1"  # 478 bricks, 163 on the ground layer
SWEEP_MISSION_S = 240.0
SWEEP_FLEETS = "10,20,30,40,50"
FLEETS: list[int] | None = None  # --fleets


def _q(xs: list[float], q: float) -> float:
    if not xs:
        return float("nan")
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


def _mavlink_run(cfg: MissionConfig, speedup: float, wall_limit_s: float) -> dict:
    """One mission with ``demo`` (mock fleet and mission on one asyncio loop), instrumented on
    that loop's clock, between mission start (every UAV airborne) and end, in mission seconds:

    - achieved factor: for each vehicle, how far the mock's sim time stamped on the positions
      the mission parsed (GLOBAL_POSITION_INT time_boot_ms) advanced per wall second, from the
      first to the last position parsed in that span; the median over the vehicles. It is K
      while the process keeps up and falls below as soon as a backlog builds up;
    - telemetry age: loop time x K - time_boot_ms at parsing, minus that vehicle's smallest
      such offset: how stale each position is when the mission reads it; and its growth (the
      median of the last quarter of the span minus that of the first);
    - mock tick late: how late each mock vehicle's timer fired after its deadline (the mock's clock);
    - mission timer late: how late a task sleeping PROBE_STEP_S again and again wakes up
      (the mission's clock: its timeouts, polls and sleeps share that loop)."""
    import asyncio

    from skymason.mission.mavlink_backend import demo
    from skymason.mock_autopilot.udp import VehicleEndpoint
    from skymason.vehicles.startup import BootClockWatch

    k = float(speedup)
    ticks: list[tuple[float, float]] = []  # (loop time, lateness in wall s)
    ages: dict[int, list[tuple[float, float]]] = {}  # id(watch) -> (loop time, loop time x k - sim time)
    probe: list[tuple[float, float]] = []  # (loop time, actual wall s of one PROBE_STEP_S / k sleep)
    marks: dict[str, float] = {}
    on_timer, feed = VehicleEndpoint._on_timer, BootClockWatch.feed

    def timed_on_timer(self):  # type: ignore[no-untyped-def]
        t = asyncio.get_running_loop().time()
        ticks.append((t, t - self._timer_when))
        on_timer(self)

    def timed_feed(self, time_boot_ms, now_s):  # type: ignore[no-untyped-def]
        t = asyncio.get_running_loop().time()
        ages.setdefault(id(self), []).append((t, t * k - time_boot_ms / 1000.0))
        feed(self, time_boot_ms, now_s)

    async def probing() -> None:
        loop = asyncio.get_running_loop()
        step = PROBE_STEP_S / k
        while True:
            t = loop.time()
            await asyncio.sleep(step)
            probe.append((t, loop.time() - t))

    def listen(rec: dict) -> None:
        if rec["event"] == "mission_start":
            marks["start"], marks["cpu_start"] = asyncio.get_running_loop().time(), time.process_time()

    async def main():  # type: ignore[no-untyped-def]
        log = EventLog()
        log.listeners.append(listen)
        p = asyncio.create_task(probing())
        try:
            async with asyncio.timeout(wall_limit_s):
                return await demo(cfg, speedup=k, log=log)
        finally:
            marks["end"], marks["cpu_end"] = asyncio.get_running_loop().time(), time.process_time()
            p.cancel()

    VehicleEndpoint._on_timer, BootClockWatch.feed = timed_on_timer, timed_feed  # type: ignore[method-assign]
    cpu0, t0 = time.process_time(), time.perf_counter()
    out: dict = {"uavs": cfg.uavs, "speedup": k, "error": None, "result": None}
    try:
        for attempt in range(3):
            try:
                out["result"], _ = asyncio.run(main())
                break
            except Exception as exc:
                # the mock's ports are free when drawn and bound later: another process on this
                # machine may take one meanwhile; that run is drawn again, not counted
                if "already in use" in str(exc) and attempt < 2:
                    ticks.clear(), ages.clear(), probe.clear(), marks.clear()
                    cpu0, t0 = time.process_time(), time.perf_counter()
                    continue
                raise
    except Exception as exc:  # a set-up that times out (in mission time) is a fleet that did not keep up
        out["error"] = f"{type(exc).__name__}: {exc}"[:120]
    finally:
        VehicleEndpoint._on_timer, BootClockWatch.feed = on_timer, feed  # type: ignore[method-assign]
    out["wall_s"], out["cpu_s"] = time.perf_counter() - t0, time.process_time() - cpu0
    if "start" not in marks:
        return out
    a, b = marks["start"], marks["end"]
    out["mission_wall_s"] = b - a
    out["mission_s"] = (b - a) * k  # the mission clock is k x loop time by construction
    out["mission_cpu"] = (marks["cpu_end"] - marks["cpu_start"]) / max(b - a, 1e-9)
    steps = [d for t, d in probe if a <= t <= b]
    out["probe_late_p99_s"] = (_q(steps, 0.99) - PROBE_STEP_S / k) * k
    rates = []
    for samples in ages.values():  # offset = t x k - sim: sim advanced (t2 - t1) x k - (o2 - o1)
        inside = [(t, o) for t, o in samples if a <= t <= b]
        if len(inside) >= 2 and inside[-1][0] > inside[0][0]:
            (t1, o1), (t2, o2) = inside[0], inside[-1]
            rates.append(((t2 - t1) * k - (o2 - o1)) / (t2 - t1))
    out["factor"] = statistics.median(rates) if rates else float("nan")
    late = [d * k for t, d in ticks if a <= t <= b]
    out["tick_late_p50_s"], out["tick_late_p99_s"] = _q(late, 0.5), _q(late, 0.99)
    age: list[tuple[float, float]] = []
    for samples in ages.values():
        inside = [(t, o) for t, o in samples if a <= t <= b]
        if inside:
            low = min(o for _, o in inside)
            age.extend((t, o - low) for t, o in inside)
    q = (b - a) / 4
    first, last = [x for t, x in age if t < a + q], [x for t, x in age if t > b - q]
    out["age_p50_s"], out["age_p99_s"] = _q([x for _, x in age], 0.5), _q([x for _, x in age], 0.99)
    out["age_max_s"] = max((x for _, x in age), default=float("nan"))
    out["age_growth_s"] = _q(last, 0.5) - _q(first, 0.5)
    out["kept_up"] = (out["error"] is None and out["factor"] >= KEEP_UP_FACTOR * k
                      and out["age_p99_s"] <= KEEP_UP_LATE_P99_S and out["age_growth_s"] <= KEEP_UP_AGE_GROWTH_S
                      and out["tick_late_p99_s"] <= KEEP_UP_LATE_P99_S and out["probe_late_p99_s"] <= KEEP_UP_LATE_P99_S)
    return out


def _keep_up_line(r: dict) -> str:
    if "factor" not in r:
        return f"did not start the mission ({r['error']})"
    return (f"achieved {r['factor']:5.1f}x; CPU {100 * r['mission_cpu']:3.0f}% of one core; telemetry age p50/p99/max "
            f"{r['age_p50_s']:.3f}/{r['age_p99_s']:.3f}/{r['age_max_s']:.3f} s, growth {r['age_growth_s']:+.3f} s; "
            f"mock tick late p50/p99 {r['tick_late_p50_s']:.3f}/{r['tick_late_p99_s']:.3f} s; mission timer late p99 "
            f"{r['probe_late_p99_s']:.3f} s")


def bench_mavlink(quick: bool) -> None:
    from skymason.planner.library import load_structure

    n = 10
    print(f"mavlink: mock fleet and mission in one process (one asyncio loop), UDP on 127.0.0.1, pymavlink backend, "
          f"p={MissionConfig().fail_prob}")
    print("  The mission and mock clocks are K x loop time by construction; what shows whether the process keeps up is\n"
          "  how far behind the loop runs, from mission start (all airborne) to its end, in mission seconds:\n"
          "  - achieved factor: mock sim time (time_boot_ms) of the positions the mission parsed, advanced per wall second\n"
          "    (median over the vehicles): K while it keeps up, less once a backlog builds up\n"
          "  - telemetry age: how stale each position is when the mission parses it (loop time x K - time_boot_ms, minus\n"
          "    that vehicle's smallest offset); growth: median age of the last quarter of the span minus the first's\n"
          "  - mock tick late: how late each mock vehicle's timer fired after its deadline (the mock's clock)\n"
          f"  - mission timer late: how late a task sleeping {PROBE_STEP_S:g} s again and again wakes (the mission's clock)\n"
          f"  KEPT UP := no set-up failure, achieved >= {KEEP_UP_FACTOR:g} x K, growth <= {KEEP_UP_AGE_GROWTH_S:g} s, and "
          f"p99 of age, tick late and timer late <= {KEEP_UP_LATE_P99_S:g} s")
    print("  load average (1/5/15 min) at the start: " + " ".join(f"{x:.2f}" for x in os.getloadavg()))
    print(f"  full mission, mbzirc2020, {n} mock vehicles (whole-run factor = makespan / wall with connect and take-off):")
    base = None
    seeds = (1,) if quick else (1, 2, 3)
    for speedup in ((20.0,) if quick else (10.0, 20.0, 40.0)):
        runs = [_mavlink_run(MissionConfig(structure="mbzirc2020", uavs=n, seed=seed), speedup, 120.0) for seed in seeds]
        for r in runs:
            assert r["error"] is None and r["result"].complete, (r["error"], r["result"] and r["result"].end_reason)
        span = statistics.median(r["result"].makespan_s for r in runs)
        wall = statistics.median(r["wall_s"] for r in runs)
        cpu = statistics.median(r["cpu_s"] for r in runs)
        base = base or span
        mid = sorted(runs, key=lambda r: r["factor"])[len(runs) // 2]
        kept = sum(r["kept_up"] for r in runs)
        print(f"    K={speedup:>2.0f}x: median mission {span:6.1f} s ({span / base:4.2f} of the first row) in {wall:4.1f} s "
              f"wall = {span / wall:5.1f}x whole run; {cpu / (n * wall * speedup / 60.0):.4f} CPU s per simulated "
              f"vehicle-minute; KEPT UP {kept}/{len(runs)} seeds", flush=True)
        print(f"           median seed: {_keep_up_line(mid)}", flush=True)
    fleets = FLEETS or [int(x) for x in SWEEP_FLEETS.split(",")]
    if quick and FLEETS is None:
        fleets = [10, 30]
    mission_s = 60.0 if quick else SWEEP_MISSION_S
    k = 10.0
    print(f"  fleet sweep at K={k:g}x: {SWEEP_WALL} ({len(load_structure(SWEEP_WALL).bricks)} bricks), mission capped at {mission_s:g} mission s, seed 1, one run per fleet:")
    largest, i = None, 0
    while i < len(fleets):
        uavs = fleets[i]
        r = _mavlink_run(MissionConfig(structure=SWEEP_WALL, uavs=uavs, seed=1, max_mission_s=mission_s), k,
                         mission_s / k + 90.0)
        res = r["result"]
        placed = "" if res is None else f"; {res.placed} bricks placed ({res.end_reason})"
        print(f"    {uavs:>3} UAVs: {'KEPT UP ' if r.get('kept_up') else 'BEHIND  '} {_keep_up_line(r)}; "
              f"wall {r['wall_s']:.0f} s ({r.get('mission_wall_s', 0):.0f} s of mission)"
              + placed + (f"; {r['error']}" if r["error"] and "factor" in r else ""), flush=True)
        if r.get("kept_up"):
            largest = uavs if largest is None else max(largest, uavs)
        if FLEETS is None and i == len(fleets) - 1 and uavs == 50 and r.get("kept_up"):
            fleets.append(60)
        i += 1
    print("  load average (1/5/15 min) at the end: " + " ".join(f"{x:.2f}" for x in os.getloadavg())
          + " (anything above ~1 is other processes sharing the cores)")
    print(f"  largest fleet that kept up at {k:g}x: {largest if largest is not None else 'none'} UAVs "
          f"(of {', '.join(map(str, fleets))}; goal 50)")


_SCALE_RUN = """
import json, sys, time
t = time.perf_counter()
from skymason.mission.config import MissionConfig
from skymason.mission.runner import simulate
r = simulate(MissionConfig(structure=sys.argv[1], uavs=int(sys.argv[2]), strategy=sys.argv[3], seed=int(sys.argv[4]),
                           watch_separation=False))
wall = time.perf_counter() - t
# the peak resident memory of this process image (VmHWM: counted from exec, unlike ru_maxrss,
# which also holds the pages of the parent it was forked from)
hwm = next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmHWM:"))
print(json.dumps({"wall_s": wall, "bricks": r.bricks, "complete": r.complete, "makespan_s": r.makespan_s,
                  "peak_kb": hwm}))
"""


def _scale_run(spec: str, uavs: int, strategy: str, seed: int) -> dict:
    """One whole mission in a fresh process (as ``skymason run`` would do it, interpreter start
    and imports aside): its wall time and the process's peak memory."""
    import json
    import subprocess

    p = subprocess.Popen([sys.executable, "-c", _SCALE_RUN, spec, str(uavs), strategy, str(seed)],
                         stdout=subprocess.PIPE, cwd=Path(__file__).resolve().parents[1], text=True)
    out = p.stdout.read() if p.stdout else ""
    _, status, _usage = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    if p.returncode:
        raise RuntimeError(f"scale run {spec} {uavs} {strategy} failed ({p.returncode})")
    r = json.loads(out.strip().splitlines()[-1])
    r["peak_mb"] = r["peak_kb"] / 1024.0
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


def bench_partition(quick: bool) -> None:
    from skymason.planner.assembly_graph import AssemblyGraph
    from skymason.planner.durations import DurationModel
    from skymason.planner.library import load_structure
    from skymason.planner.partition import eq10, make_partition

    sizes = list(SCALE_WALLS)[: list(SCALE_WALLS).index(SCALE_MAX) + 1]
    fleets = (3, 10, 100)
    budgets = (0.0, 0.25, 1.0)
    model = DurationModel()
    print(f"partition: metis, seed 0, generated walls, one run each (the search is deterministic without a budget); "
          f"budgets of {', '.join(f'{b:g}' for b in budgets)} s measured with time.perf_counter")
    free: dict[tuple[str, int], tuple[int, float]] = {}
    for size in sizes:
        g = AssemblyGraph(load_structure(SCALE_WALLS[size]))
        for uavs in fleets:
            t = time.perf_counter()
            p = make_partition("metis", g, model, uavs, seed=0)
            dt = time.perf_counter() - t
            free[size, uavs] = (len(g.graph), dt)
            row = f"  {len(g.graph):>7,} bricks {uavs:>4} UAVs: {dt:6.2f} s, eq. 10 = {eq10(g, p):>6,}"
            if not quick or size == "1k":
                for b in budgets:
                    t = time.perf_counter()
                    q = make_partition("metis", g, model, uavs, seed=0, time_budget_s=b, clock=time.perf_counter)
                    row += f" | budget {b:g} s: {time.perf_counter() - t:5.2f} s, eq. 10 = {eq10(g, q):>6,}"
            print(row, flush=True)
    print("  growth exponent of the unbudgeted time with the bricks (per fleet), and with the UAVs (per wall):")
    for uavs in fleets:
        ge = _growth([free[z, uavs] for z in sizes])
        print(f"    {uavs:>4} UAVs: {'-' if ge is None else f'{ge:.2f}'}")
    for size in sizes:
        gu = _growth([(u, free[size, u][1]) for u in fleets])
        print(f"    {free[size, 3][0]:>7,} bricks: {'-' if gu is None else f'{gu:.2f}'} (3 -> 100 UAVs)")


SECTIONS = {"missions": bench_missions, "decisions": bench_decisions, "decentralized": bench_decentralized,
            "mavlink": bench_mavlink, "scale": bench_scale,
            "partition": bench_partition}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sections", nargs="*", metavar="SECTION", help=f"sections to run: {', '.join(SECTIONS)} (default: all)")
    ap.add_argument("--quick", action="store_true", help="smaller sizes, for a smoke run")
    ap.add_argument("--scale-max", choices=list(SCALE_WALLS), default=SCALE_MAX,
                    help=f"largest wall of the scale section (default {SCALE_MAX}; 100k takes minutes)")
    ap.add_argument("--fleets", metavar="N,N,...", default=None,
                    help=f"fleets of the mavlink section's 10x sweep (default {SWEEP_FLEETS}, and 60 if 50 keeps up)")
    a = ap.parse_args()
    globals()["SCALE_MAX"] = a.scale_max
    if a.fleets is not None:
        try:
            globals()["FLEETS"] = [int(x) for x in a.fleets.split(",") if x.strip()]
        except ValueError:
            ap.error(f"--fleets: whole numbers separated by commas, got {a.fleets!r}")
    print(f"skymason benchmark on {platform.machine()} {platform.python_implementation()} {platform.python_version()}, "
          f"{os.cpu_count()} cores")
    unknown = set(a.sections) - set(SECTIONS)
    if unknown:
        ap.error(f"unknown section(s) {sorted(unknown)}; choose from {', '.join(SECTIONS)}")
    for name in a.sections or SECTIONS:
        SECTIONS[name](a.quick)


if __name__ == "__main__":
    main()

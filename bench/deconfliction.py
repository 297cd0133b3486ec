"""Separation losses and the price of deconfliction (issue 10). Prints a table; asserts nothing.

    .venv/bin/python bench/deconfliction.py [--runs 100] [--jobs 2]

For each wall (icuas2020, mbzirc2020) and fleet size (3, 5, 10 UAVs), seeds 0..runs-1, p = 0.25,
centralized planner: the same missions without and with --deconflict. Reported per row: the
separation losses (total, runs with any), the minimum separation reached (the smallest over
the runs), completion, the median makespans, and the makespan ratio deconflicted /
undeconflicted (median over the seeds both completed)."""

from __future__ import annotations

import argparse
import statistics
import time
from concurrent.futures import ProcessPoolExecutor


def one(args: tuple[str, int, int, bool]) -> tuple[bool, float | None, int, float | None]:
    from mission.config import MissionConfig
    from mission.runner import simulate

    structure, uavs, seed, deconflict = args
    r = simulate(MissionConfig(structure=structure, uavs=uavs, seed=seed, deconflict=deconflict, max_mission_s=6000.0))
    return r.complete, r.makespan_s, r.separation_losses or 0, r.min_separation_m


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--uavs", type=int, nargs="+", default=[3, 5, 10])
    ap.add_argument("--walls", nargs="+", default=["icuas2020", "mbzirc2020"])
    a = ap.parse_args()
    t0 = time.perf_counter()
    print(f"{'wall':<11} {'UAVs':>4}  {'losses before':>14} {'after':>6}  {'min sep before':>14} {'after':>6}  "
          f"{'complete after':>14}  {'makespan before':>15} {'after (median s)':>16}  {'after/before (median)':>21}")
    with ProcessPoolExecutor(a.jobs) as pool:
        for structure in a.walls:
            for uavs in a.uavs:
                before = list(pool.map(one, [(structure, uavs, s, False) for s in range(a.runs)], chunksize=5))
                after = list(pool.map(one, [(structure, uavs, s, True) for s in range(a.runs)], chunksize=5))
                ratios = [x[1] / y[1] for x, y in zip(after, before) if x[0] and y[0]]
                med = lambda rs: statistics.median([r[1] for r in rs if r[0]] or [float("nan")])  # noqa: E731
                mins = lambda rs: min((r[3] for r in rs if r[3] is not None), default=float("nan"))  # noqa: E731
                print(f"{structure:<11} {uavs:>4}  {sum(r[2] for r in before):>6} ({sum(r[2] > 0 for r in before):>3} runs)"
                      f" {sum(r[2] for r in after):>6}  {mins(before):>14.2f} {mins(after):>6.2f}  "
                      f"{sum(r[0] for r in after):>9}/{a.runs:<4}  {med(before):>15.1f} {med(after):>16.1f}  "
                      f"{statistics.median(ratios) if ratios else float('nan'):>21.2f}",
                      flush=True)
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()

"""Separation losses and the price of deconfliction (issue 10). Prints tables; asserts nothing.

    .venv/bin/python bench/deconfliction.py [--runs 100] [--jobs 2] [--uavs 3 5 10]
    .venv/bin/python bench/deconfliction.py --runs 0 --mavlink-seeds 3     # the MAVLink table only

Simulated: for each strategy (centralized: airspace reservations; communication-less: lanes and
turns), wall (icuas2020, mbzirc2020) and fleet size (3, 5, 10 UAVs), seeds 0..runs-1, p = 0.25:
the same missions without and with --deconflict.
Per row: the separation losses (total, runs with any), the minimum separation reached (the
smallest over the runs), completion, the median makespans and active ratios, and the median
makespan ratio deconflicted / undeconflicted (over the seeds both completed).

MAVLink (``--mavlink-seeds K``): the same comparison on the mock autopilot over UDP (pymavlink
backend, 20x), seeds 0..K-1, for icuas2020 and mbzirc2020 with 3 and 10 vehicles; the losses
and the minimum separation are the mock's own, from its vehicles' physics."""

from __future__ import annotations

import argparse
import asyncio
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

Row = tuple[bool, float | None, int, float | None, float]


def one(args: tuple[str, str, int, int, bool]) -> Row:
    from skymason.mission.config import MissionConfig
    from skymason.mission.runner import simulate

    strategy, structure, uavs, seed, deconflict = args
    r = simulate(MissionConfig(structure=structure, uavs=uavs, seed=seed, strategy=strategy, deconflict=deconflict,
                               max_mission_s=8000.0))
    return r.complete, r.makespan_s, r.separation_losses or 0, r.min_separation_m, r.active_ratio


def one_mavlink(args: tuple[str, str, int, int, bool]) -> Row:
    from skymason.mission.config import MissionConfig
    from skymason.mission.mavlink_backend import demo

    strategy, structure, uavs, seed, deconflict = args
    r, mock = asyncio.run(demo(MissionConfig(structure=structure, uavs=uavs, seed=seed, strategy=strategy,
                                             deconflict=deconflict), speedup=20.0))
    return r.complete, r.makespan_s, mock["separation_losses"], mock["min_separation_m"], r.active_ratio


HEADER = (f"{'wall':<11} {'UAVs':>4}  {'losses before':>14} {'after':>6}  {'min sep before':>14} {'after':>6}  "
          f"{'complete after':>14}  {'makespan before':>15} {'after':>7}  {'ratio':>5}  {'active before':>13} {'after':>6}")


def row(structure: str, uavs: int, runs: int, before: list[Row], after: list[Row]) -> str:
    ratios = [x[1] / y[1] for x, y in zip(after, before) if x[0] and y[0] and x[1] and y[1]]

    def med(rs: list[Row], i: int) -> float:
        return statistics.median([r[i] for r in rs if r[0]] or [float("nan")])

    def mins(rs: list[Row]) -> float:
        return min((r[3] for r in rs if r[3] is not None), default=float("nan"))

    return (f"{structure:<11} {uavs:>4}  {sum(r[2] for r in before):>6} ({sum(r[2] > 0 for r in before):>3} runs)"
            f" {sum(r[2] for r in after):>6}  {mins(before):>14.2f} {mins(after):>6.2f}  "
            f"{sum(r[0] for r in after):>9}/{runs:<4}  {med(before, 1):>15.1f} {med(after, 1):>7.1f}  "
            f"{statistics.median(ratios) if ratios else float('nan'):>5.2f}  {med(before, 4):>13.3f} {med(after, 4):>6.3f}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=100, help="simulated seeds per row (0: skip)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--uavs", type=int, nargs="+", default=[3, 5, 10])
    ap.add_argument("--walls", nargs="+", default=["icuas2020", "mbzirc2020"])
    ap.add_argument("--strategies", nargs="+", default=["centralized", "decentralized"])
    ap.add_argument("--mavlink-seeds", type=int, default=0, help="MAVLink (mock autopilot) seeds per row (default 0: skip)")
    a = ap.parse_args()
    t0 = time.perf_counter()
    for strategy in a.strategies:
        if a.runs:
            print(f"\n{strategy}: simulated vehicles (virtual time), p = 0.25; medians over the seeds")
            print(HEADER)
            with ProcessPoolExecutor(a.jobs) as pool:
                for structure in a.walls:
                    for uavs in a.uavs:
                        args = [(strategy, structure, uavs, s) for s in range(a.runs)]
                        before = list(pool.map(one, [(*x, False) for x in args], chunksize=5))
                        after = list(pool.map(one, [(*x, True) for x in args], chunksize=5))
                        print(row(structure, uavs, a.runs, before, after), flush=True)
        if a.mavlink_seeds:
            print(f"\n{strategy}: MAVLink, the mock autopilot over UDP at 20x (losses and separation seen by the mock); "
                  "one mission at a time")
            print(HEADER)
            for structure in a.walls:
                for uavs in (3, 10):
                    args = [(strategy, structure, uavs, s) for s in range(a.mavlink_seeds)]
                    before = [one_mavlink((*x, False)) for x in args]
                    after = [one_mavlink((*x, True)) for x in args]
                    print(row(structure, uavs, a.mavlink_seeds, before, after), flush=True)
    print(f"({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()

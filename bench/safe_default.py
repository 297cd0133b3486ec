"""Issue 19's figures, on the default (deconflicted) path. Prints tables; asserts nothing.

    .venv/bin/python bench/safe_default.py [--runs 100] [--jobs 2] [--time-limit 20] [--skip-optimal]

1. p = 0: the default centralized mission's makespan against the best schedule (and the
   proven bound) of the deconflicted CP-SAT models (``experiment optimal --deconflict
   gated+full`` and ``gated``: slots closer than the separation exclusive during approach
   and place, with and without a 3 m clearance between visits), icuas2020 and mbzirc2020 at
   3, 5 and 10 UAVs.
2. p = 0.25, seeds 0..runs-1: median makespans of both strategies, deconflicted (the
   default), at 3, 5 and 10 UAVs; whether adding UAVs ever makes it slower; the
   communication-less / centralized ratio; separation losses (must be 0).
3. Simulated missions per second, deconflicted and not, and with the separation watch off
   (icuas2020, 3 UAVs, p = 0.25, one process).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

WALLS = ("icuas2020", "mbzirc2020")
FLEETS = (3, 5, 10)


def one(args: tuple[str, str, int, int]) -> tuple[bool, float | None, int]:
    from skymason.mission.config import MissionConfig
    from skymason.mission.runner import simulate

    strategy, structure, uavs, seed = args
    r = simulate(MissionConfig(structure=structure, uavs=uavs, seed=seed, strategy=strategy, max_mission_s=8000.0))
    return r.complete, r.makespan_s, r.separation_losses or 0


def optimal_table(time_limit_s: float, model: str) -> None:
    from skymason.mission.optimal_experiment import optimal_experiment

    rows = optimal_experiment(WALLS, FLEETS, time_limit_s=time_limit_s, deconflict=model)
    print(f"\np = 0, deconflicted: the default centralized mission against the deconflicted CP-SAT model '{model}'")
    print(f"{'wall':<11} {'UAVs':>4}  {'mission s':>9}  {'CP-SAT best':>11}  {'bound':>7}  {'ratio':>5}")
    for r in rows:
        if r["strategy"] != "centralized" or r.get("heuristic") != "h4" or not r.get("risky"):
            continue
        best = next(x for x in rows if x["structure"] == r["structure"] and x["uavs"] == r["uavs"]
                    and x["strategy"] == "cp-sat")
        ms, opt, bound = r["makespan_s"], best["makespan_s"], best.get("bound_s")
        ratio = f"{ms / opt:.3f}" if ms and opt else "-"
        print(f"{r['structure']:<11} {r['uavs']:>4}  {ms or float('nan'):>9.1f}  {opt or float('nan'):>11.1f}  "
              f"{bound or float('nan'):>7.1f}  {ratio:>5}")


def p25_table(runs: int, jobs: int) -> None:
    print(f"\np = 0.25, deconflicted (the default), medians of {runs} seeds")
    print(f"{'wall':<11} {'strategy':<15} " + "  ".join(f"{n:>3} UAVs" for n in FLEETS)
          + "  never slower  losses  complete")
    med: dict[tuple[str, str, int], float] = {}
    with ProcessPoolExecutor(jobs) as ex:
        for wall in WALLS:
            for strategy in ("centralized", "decentralized"):
                cells, losses, done, total = [], 0, 0, 0
                for n in FLEETS:
                    res = list(ex.map(one, [(strategy, wall, n, s) for s in range(runs)]))
                    ms = [r[1] for r in res if r[0] and r[1] is not None]
                    med[wall, strategy, n] = statistics.median(ms) if ms else float("nan")
                    losses += sum(r[2] for r in res)
                    done += sum(r[0] for r in res)
                    total += len(res)
                    cells.append(med[wall, strategy, n])
                mono = all(b <= a for a, b in zip(cells, cells[1:]))
                print(f"{wall:<11} {strategy:<15} " + "  ".join(f"{c:>8.1f}" for c in cells)
                      + f"  {'yes' if mono else 'no':>12}  {losses:>6}  {done}/{total}", flush=True)
    print("\ncommunication-less / centralized (medians, p = 0.25)")
    for wall in WALLS:
        print(f"{wall:<11} " + "  ".join(f"{n} UAVs {med[wall, 'decentralized', n] / med[wall, 'centralized', n]:.2f}"
                                         for n in FLEETS))


def rates() -> None:
    from skymason.mission.config import MissionConfig
    from skymason.mission.runner import simulate

    def per_s(**kw: object) -> float:
        t = time.perf_counter()
        for s in range(30):
            simulate(MissionConfig(seed=s, **kw))  # type: ignore[arg-type]
        return 30 / (time.perf_counter() - t)

    plain, watched = per_s(deconflict=False, watch_separation=False), per_s(deconflict=False)
    unwatched, deconflicted = per_s(watch_separation=False), per_s()
    print("\nsimulated missions per second (icuas2020, 3 UAVs, p = 0.25, one process, 30 seeds)")
    print(f"  undeconflicted, no separation watch  {plain:7.1f}")
    print(f"  undeconflicted, watched              {watched:7.1f}  (watching costs {100 * (1 - watched / plain):.0f} %)")
    print(f"  deconflicted, no separation watch    {unwatched:7.1f}")
    print(f"  deconflicted, watched (the default)  {deconflicted:7.1f}  (watching costs "
          f"{100 * (1 - deconflicted / unwatched):.0f} %; {deconflicted / plain:.2f}x the undeconflicted plain rate)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--time-limit", type=float, default=20.0)
    ap.add_argument("--skip-optimal", action="store_true")
    a = ap.parse_args()
    if not a.skip_optimal:
        # gated+full: approach and place exclusive at slots closer than the separation, and the
        # UAV leaving flies 3 m before the next comes in (the reference, 162.9 s on
        # icuas2020 with 3 UAVs); gated: the same without that clearance (more permissive)
        for model in ("gated+full", "gated"):
            optimal_table(a.time_limit, model)
    p25_table(a.runs, a.jobs)
    rates()


if __name__ == "__main__":
    main()

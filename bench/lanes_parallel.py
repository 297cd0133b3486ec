"""Communication-less deconflicted makespan against centralized deconflicted (issue 19, item 4).
Prints one row per strategy, wall and fleet size, then the ratios; asserts nothing.

    .venv/bin/python bench/lanes_parallel.py [--seeds 20] [--uavs 3 10] [--walls icuas2020 mbzirc2020] [--p 0.25]

Seeds 0..seeds-1, simulated vehicles, ``deconflict=True``; per row: how many runs completed, the
median makespan (over the completed runs), the separation losses (all runs), the CPU seconds.
The ratio is the median communication-less makespan over the median centralized one."""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def one(args: tuple[str, str, int, int, bool, float]) -> tuple[tuple[str, str, int, int, bool, float], bool, float | None,
                                                                int, float]:
    from skymason.mission.config import MissionConfig
    from skymason.mission.runner import simulate

    strategy, structure, uavs, seed, deconflict, p = args
    t = time.perf_counter()
    r = simulate(MissionConfig(structure=structure, uavs=uavs, seed=seed, strategy=strategy, deconflict=deconflict,
                               fail_prob=p, max_mission_s=8000.0))
    return args, r.complete, r.makespan_s, r.separation_losses or 0, time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--uavs", type=int, nargs="+", default=[3, 10])
    ap.add_argument("--walls", nargs="+", default=["icuas2020", "mbzirc2020"])
    ap.add_argument("--strategies", nargs="+", default=["centralized", "decentralized"])
    ap.add_argument("--no-deconflict", action="store_true")
    ap.add_argument("--p", type=float, default=0.25)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default=None, help="write the makespans as JSON here")
    a = ap.parse_args()
    jobs = [(s, w, n, k, not a.no_deconflict, a.p) for w in a.walls for n in a.uavs for s in a.strategies
            for k in range(a.seeds)]
    res: dict[tuple[str, str, int], list[tuple[bool, float | None, int, float]]] = {}
    with ProcessPoolExecutor(a.jobs) as ex:
        for args, ok, m, loss, dt in ex.map(one, jobs):
            res.setdefault(args[:3], []).append((ok, m, loss, dt))
    out: dict[str, list[float]] = {}
    for (s, w, n), rs in res.items():
        ms = [m for ok, m, _, _ in rs if ok and m is not None]
        out[f"{s}/{w}/{n}"] = ms
        print(f"{s:<13} {w:<11} {n:>3}  complete {sum(r[0] for r in rs)}/{len(rs)}  median "
              f"{statistics.median(ms) if ms else float('nan'):8.1f}  losses {sum(r[2] for r in rs)}  "
              f"cpu {sum(r[3] for r in rs):6.1f}s", flush=True)
    for w in a.walls:
        for n in a.uavs:
            c, d = out.get(f"centralized/{w}/{n}"), out.get(f"decentralized/{w}/{n}")
            if c and d:
                print(f"ratio {w} {n}: {statistics.median(d) / statistics.median(c):.2f}")
    if a.out:
        Path(a.out).write_text(json.dumps(out), encoding="utf-8")


if __name__ == "__main__":
    main()

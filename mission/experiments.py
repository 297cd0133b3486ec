"""Monte Carlo experiments of the paper's section VI, spread over worker processes.

Each run is one full mission (the real mission code on virtual time). Rows report medians
and quartiles over ``runs`` seeds (0..runs-1), so a row is reproducible.
"""

from __future__ import annotations

import os
import statistics
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from mission.config import MissionConfig

__all__ = ["run_many", "table1", "format_table", "PAPER_TABLE1"]

PAPER_TABLE1 = {
    ("h0", False): (267, 0.60), ("h1", False): (263, 0.62), ("h2", False): (262, 0.62),
    ("h3", False): (249, 0.66), ("h3", True): (169, 0.88),
}
"""Table I of the paper: (execution time s, active ratio)."""


def _run_chunk(cfgs: Sequence[MissionConfig]) -> list[dict[str, Any]]:
    from mission.runner import simulate
    from mission.virtual_time import VirtualTimeLoop

    loop = VirtualTimeLoop()
    try:
        return [simulate(c, loop=loop).summary() for c in cfgs]
    finally:
        loop.close()


def run_many(cfgs: Sequence[MissionConfig], *, jobs: int | None = None, progress: bool = False,
             desc: str = "missions") -> list[dict[str, Any]]:
    """Run every config (one mission each) and return their summaries in order."""
    jobs = jobs or os.cpu_count() or 1
    chunk = max(1, min(50, len(cfgs) // (jobs * 4) or 1))
    chunks = [cfgs[i:i + chunk] for i in range(0, len(cfgs), chunk)]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(cfgs), desc=desc, unit="mission", leave=False)
    out: list[dict[str, Any]] = []
    try:
        if jobs == 1:
            for c in chunks:
                out.extend(_run_chunk(c))
                if bar:
                    bar.update(len(c))
        else:
            with ProcessPoolExecutor(max_workers=jobs) as pool:
                for c, res in zip(chunks, pool.map(_run_chunk, chunks)):
                    out.extend(res)
                    if bar:
                        bar.update(len(c))
    finally:
        if bar:
            bar.close()
    return out


def _quartiles(xs: Iterable[float]) -> tuple[float, float, float]:
    v = sorted(xs)
    if len(v) < 2:
        return (v[0], v[0], v[0]) if v else (float("nan"),) * 3
    q = statistics.quantiles(v, n=4)
    return q[0], statistics.median(v), q[2]


def table1(structure: str = "icuas2020", *, uavs: int = 3, runs: int = 100, fail_prob: float = 0.25,
           jobs: int | None = None, progress: bool = False) -> list[dict[str, Any]]:
    """The rows of Table I: h0-h3 without risky allocations, then h3 with them; then skymason's
    h4 (critical path first) without and with them."""
    rows = []
    for h, risky in [("h0", False), ("h1", False), ("h2", False), ("h3", False), ("h3", True), ("h4", False), ("h4", True)]:
        cfgs = [MissionConfig(structure=structure, uavs=uavs, heuristic=h, risky=risky, fail_prob=fail_prob, seed=s)
                for s in range(runs)]
        res = run_many(cfgs, jobs=jobs, progress=progress, desc=f"{h} risky={risky}")
        done = [r for r in res if r["complete"]]
        mk = _quartiles(r["makespan_s"] for r in done)
        ar = _quartiles(r["active_ratio"] for r in res)
        paper = PAPER_TABLE1.get((h, risky)) if structure == "icuas2020" and uavs == 3 else None
        rows.append({
            "heuristic": h, "risky": risky, "runs": runs, "complete": len(done),
            "makespan_median_s": round(mk[1], 1), "makespan_q1_s": round(mk[0], 1), "makespan_q3_s": round(mk[2], 1),
            "active_ratio_median": round(ar[1], 3),
            "lower_bound_s": round(res[0]["lower_bound_s"], 1),
            "paper_makespan_s": paper[0] if paper else None, "paper_active_ratio": paper[1] if paper else None,
        })
    return rows


def format_table(rows: list[dict[str, Any]]) -> str:
    lines = ["heuristic  risky  execution time (median [q1-q3])  active ratio   paper",
             "---------  -----  -------------------------------  ------------   ----------"]
    for r in rows:
        paper = "-" if r["paper_makespan_s"] is None else f"{r['paper_makespan_s']} s, {100 * r['paper_active_ratio']:.0f}%"
        lines.append(f"{r['heuristic']:<9}  {'yes' if r['risky'] else 'no':<5}  "
                     f"{r['makespan_median_s']:>7.1f} s [{r['makespan_q1_s']:.1f}-{r['makespan_q3_s']:.1f}]"
                     f"{'':<8}  {100 * r['active_ratio_median']:>6.1f}%       {paper}")
    lines.append(f"lower bound (expected durations): {rows[0]['lower_bound_s']} s; {rows[0]['runs']} runs per row, seeds 0..{rows[0]['runs'] - 1}")
    return "\n".join(lines)


def _summ(res: list[dict[str, Any]]) -> dict[str, Any]:
    done = [r for r in res if r["complete"]]
    mk = _quartiles(r["makespan_s"] for r in done)
    ar = _quartiles(r["active_ratio"] for r in res)
    re = _quartiles(r["reallocations"] for r in res)
    dr = _quartiles(r["dropped_bricks"] for r in res)
    return {
        "runs": len(res), "complete": len(done),
        "makespan_median_s": round(mk[1], 1), "makespan_q1_s": round(mk[0], 1), "makespan_q3_s": round(mk[2], 1),
        "active_ratio_median": round(ar[1], 3),
        "reallocations_median": re[1], "reallocations_mean": round(statistics.fmean(r["reallocations"] for r in res), 2),
        "dropped_median": dr[1], "dropped_mean": round(statistics.fmean(r["dropped_bricks"] for r in res), 2),
    }


def fig11(structure: str = "icuas2020", *, uavs: int = 3, runs: int = 100, fail_prob: float = 0.25,
          thresholds: Sequence[float] = tuple(range(1, 11)), partition: str = "metis", policy: str = "uniform",
          takeover: str = "threshold", jobs: int | None = None, progress: bool = False) -> list[dict[str, Any]]:
    """Fig. 11: the communication-less strategy for re-allocation thresholds 1..10 s."""
    rows = []
    for th in thresholds:
        cfgs = [MissionConfig(structure=structure, uavs=uavs, strategy="decentralized", threshold_s=float(th),
                              partition=partition, policy=policy, takeover=takeover, fail_prob=fail_prob, seed=s)
                for s in range(runs)]
        res = run_many(cfgs, jobs=jobs, progress=progress, desc=f"threshold {th:g} s")
        rows.append({"threshold_s": float(th), **_summ(res)})
    return rows


def partitions(structure: str = "icuas2020", *, uavs: int = 3, runs: int = 100, fail_prob: float = 0.25,
               methods: Sequence[str] = ("metis", "columns", "layered", "sparse"), threshold_s: float = 5.0,
               takeover: str = "threshold", jobs: int | None = None, progress: bool = False) -> list[dict[str, Any]]:
    """Offline partitions compared (Fig. 7 cases): eq. 10 and the makespan they lead to."""
    from planner.assembly_graph import AssemblyGraph
    from planner.durations import DurationModel
    from planner.library import load_structure
    from planner.partition import interdependencies, make_partition

    g = AssemblyGraph(load_structure(structure))
    model = DurationModel(fail_prob=fail_prob)
    rows = []
    for m in methods:
        rep = interdependencies(g, make_partition(m, g, model, uavs), model)
        cfgs = [MissionConfig(structure=structure, uavs=uavs, strategy="decentralized", threshold_s=threshold_s,
                              partition=m, takeover=takeover, fail_prob=fail_prob, seed=s) for s in range(runs)]
        res = run_many(cfgs, jobs=jobs, progress=progress, desc=f"partition {m}")
        rows.append({"partition": m, "eq10": rep.eq10, "direct": rep.direct, "indirect": rep.indirect,
                     "imbalance": round(rep.imbalance, 3), **_summ(res)})
    return rows


def format_rows(rows: list[dict[str, Any]], first: str) -> str:
    """A plain table of Fig. 11 / partition rows."""
    cols = [first] + [c for c in ("eq10", "direct", "indirect", "imbalance") if c in rows[0]] + [
        "makespan_median_s", "makespan_q1_s", "makespan_q3_s", "active_ratio_median", "reallocations_mean",
        "dropped_mean", "complete"]
    head = "  ".join(f"{c:>{max(len(c), 8)}}" for c in cols)
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append("  ".join(f"{r[c]!s:>{max(len(c), 8)}}" for c in cols))
    return "\n".join(lines)

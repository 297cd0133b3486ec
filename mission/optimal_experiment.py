"""How far the strategies are from an optimal schedule, with nothing failing (p = 0).

For each structure and UAV count, every strategy is simulated once with p = 0 and no faults
(the random heuristic h0 over a few seeds, median reported), then CP-SAT searches the
deterministic problem (:mod:`skymason.planner.optimal`), starting from the best simulated schedule.
Each strategy's makespan is compared with the best schedule found and with the solver's
proven lower bound. A simulated run at p = 0 is a feasible schedule of the same problem, so
its makespan can never be below that bound: each row says whether it is (``consistent``).

*Deconflicted* (``deconflict``; by default as :class:`~skymason.mission.config.MissionConfig`
has it): every strategy flies deconflicted (:mod:`skymason.mission.deconflict`: own pick pads,
granted routes, transit layers), and CP-SAT solves the problem with a separation
(:func:`~skymason.planner.optimal.solve_optimal`'s ``separation``, the missions' protected
volume): the exclusive stretches at slots closer than the separation may not overlap
(``"gated"``: the flight from the safe point to the slot and the place; ``"place"``: the
place only), optionally a clearance apart (``"+least"``, ``"+full"``; see
:data:`~skymason.planner.optimal.CLEARANCES`). The UAVs start where the deconfliction plan
boots them (:meth:`~skymason.planner.airspace.AirspacePlan.spawn`). That model is the
reference of what is physically possible, not a relaxation of the deconflicted simulator
in every detail (the simulated UAVs fetch at their own pads, not at the stock hover point,
and a UAV may wait just outside a work zone rather than at the safe point), so a
deconflicted row below the bound is possible in principle, and flagged.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

from skymason.planner.optimal import CLEARANCES, EXCLUSIVE, solve_optimal
from skymason.planner.separation import Separation
from skymason.planner.structure import Structure
from skymason.mission.config import MissionConfig
from skymason.mission.events import EventLog

if TYPE_CHECKING:
    from skymason.mission.virtual_time import VirtualTimeLoop

__all__ = ["optimal_experiment", "format_optimal", "HEURISTICS", "H0_SEEDS", "DECONFLICT_MODELS"]

DECONFLICT_MODELS = ("off",) + tuple(e + ("" if c == "none" else f"+{c}") for e in EXCLUSIVE for c in CLEARANCES)
"""``deconflict`` as text: ``"off"``, or the exclusive stretch and the clearance of the
separation model (``"gated"``, ``"gated+least"``, ..., ``"place+full"``)."""

HEURISTICS = ("h0", "h1", "h2", "h3", "h4")
H0_SEEDS = 5
"""Seeds of the random heuristic h0 (its median is reported)."""


def _simulate(cfg: MissionConfig, loop: VirtualTimeLoop | None) -> tuple[float | None, list[list[int]], int | None]:
    """The makespan of one run, each UAV's placed bricks in order, and its separation losses
    (``None`` if not watched)."""
    from skymason.mission.runner import simulate

    log = EventLog()
    r = simulate(cfg, loop=loop, log=log)
    orders = [[rec["brick"] for rec in log.records if rec["event"] == "place_ok" and rec["uav"] == k]
              for k in range(1, cfg.uavs + 1)]
    return (r.makespan_s if r.complete else None), orders, r.separation_losses


def _deconflict_model(deconflict: bool | str | None) -> tuple[str, str] | None:
    """``(exclusive, clearance)`` of the separation model, or ``None`` (not deconflicted)."""
    if deconflict is None:
        deconflict = MissionConfig().deconflict
    if deconflict is True:
        return "gated", "none"
    if deconflict is False or deconflict == "off":
        return None
    if deconflict not in DECONFLICT_MODELS:
        raise ValueError(f"unknown deconfliction model {deconflict!r}: one of {', '.join(DECONFLICT_MODELS)}")
    exclusive, _, clearance = deconflict.partition("+")
    return exclusive, clearance or "none"


def _ratio(a: float | None, b: float) -> float | None:
    return None if a is None or b <= 0 else a / b


def optimal_experiment(
    structures: Iterable[str | Structure] = ("icuas2020", "mbzirc2020"),
    uav_counts: Sequence[int] = (2, 3, 5),
    time_limit_s: float = 30.0,
    progress: bool = False,
    *,
    workers: int = 2,
    seed: int = 0,
    deconflict: bool | str | None = None,
) -> list[dict[str, Any]]:
    """One row per (structure, UAV count, strategy); see the module docstring.

    Each row has ``structure``, ``uavs``, ``strategy`` (``centralized``, ``decentralized``
    or ``cp-sat``), ``heuristic``, ``risky``, ``label``, ``runs``, ``makespan_s`` (``None``
    if a run did not complete), ``vs_best`` and ``vs_bound`` (makespan over the best schedule
    found and over the solver's bound), ``consistent`` (makespan >= bound), and the solver's
    ``best_s``, ``bound_s``, ``status``, ``solve_s``, ``time_limit_s``. ``time_limit_s``,
    ``workers`` and ``seed`` go to CP-SAT for each (structure, UAV count).

    ``deconflict``: ``None`` (default) as :class:`MissionConfig` has it, ``True`` (the
    ``"gated"`` model), ``False``, or one of :data:`DECONFLICT_MODELS` (module docstring).
    Rows also have ``deconflict`` (the model's name, or ``None``), ``separation_losses`` of
    each simulated run (``None`` where not watched; the median for h0) and the solver's
    ``cliques``.
    """
    from skymason.mission.runner import SIMULATED_SLOT_S, deconfliction_plan, prepare, simulated_margin_m, spawn_point
    from skymason.mission.virtual_time import VirtualTimeLoop

    sep_model = _deconflict_model(deconflict)
    dec = sep_model is not None
    model_name = None if sep_model is None else sep_model[0] + ("" if sep_model[1] == "none" else f"+{sep_model[1]}")

    cases = [(s, n) for s in structures for n in uav_counts]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(cases), desc="optimal reference", unit="case", leave=False)
    rows: list[dict[str, Any]] = []
    loop = VirtualTimeLoop()
    try:
        for s, n in cases:
            base = MissionConfig(structure=s, uavs=n, fail_prob=0.0, deconflict=dec)
            prep = prepare(base)
            name = prep.structure.name
            runs: list[dict[str, Any]] = []
            best_orders, best_sim = None, float("inf")

            def run(cfg: MissionConfig) -> tuple[float | None, int | None]:
                nonlocal best_orders, best_sim
                mk, orders, losses = _simulate(cfg, loop)
                if mk is not None and mk < best_sim:
                    best_orders, best_sim = orders, mk
                return mk, losses

            for h in HEURISTICS:
                for risky in (False, True):
                    seeds = range(H0_SEEDS) if h == "h0" else (0,)
                    got = [run(MissionConfig(structure=s, uavs=n, fail_prob=0.0, heuristic=h, risky=risky, seed=k,
                                             deconflict=dec))
                           for k in seeds]
                    done = [x for x, _ in got if x is not None]
                    lost = [x for _, x in got if x is not None]
                    label = f"{h} {'risky' if risky else 'safe'}"
                    runs.append({
                        "strategy": "centralized", "heuristic": h, "risky": risky, "runs": len(got),
                        "label": label + (f" (median of {len(got)})" if len(got) > 1 else ""),
                        "makespan_s": statistics.median(done) if len(done) == len(got) else None,
                        "separation_losses": statistics.median(lost) if len(lost) == len(got) else None,
                    })
            mk, losses = run(MissionConfig(structure=s, uavs=n, fail_prob=0.0, strategy="decentralized", deconflict=dec))
            runs.append({"strategy": "decentralized", "heuristic": None, "risky": None, "runs": 1,
                         "label": "communication-less", "makespan_s": mk, "separation_losses": losses})

            if sep_model is not None:  # where the deconfliction boots the UAVs (the centralized plan's)
                plan = deconfliction_plan(base, prep, n, simulated_margin_m(base), SIMULATED_SLOT_S)
                spawn = [plan.spawn(k) for k in range(1, n + 1)]
            else:
                spawn = [spawn_point(prep.structure, k, n) for k in range(1, n + 1)]
            t0 = time.perf_counter()
            sep = Separation(base.separation_m, base.separation_height_m) if sep_model is not None else None
            exclusive, clearance = sep_model if sep_model is not None else ("gated", "none")
            res = solve_optimal(prep.graph, prep.model, n, spawn=spawn, time_limit_s=time_limit_s, workers=workers,
                                seed=seed, hint=best_orders, separation=sep, exclusive=exclusive, clearance=clearance)
            solver = {"best_s": res.makespan_s, "bound_s": res.bound_s, "status": res.status,
                      "solve_s": time.perf_counter() - t0, "time_limit_s": time_limit_s,
                      "deconflict": model_name, "cliques": res.cliques}
            runs.append({"strategy": "cp-sat", "heuristic": None, "risky": None, "runs": 1,
                         "label": f"CP-SAT ({res.status})", "makespan_s": res.makespan_s, "separation_losses": None,
                         "schedule": [list(o) for o in res.orders]})
            for r in runs:
                mk = r["makespan_s"]
                rows.append({
                    "structure": name, "uavs": n, **r,
                    "vs_best": _ratio(mk, res.makespan_s), "vs_bound": _ratio(mk, res.bound_s),
                    "consistent": mk is None or mk >= res.bound_s - 1e-6,
                    **solver,
                })
            if bar:
                bar.update(1)
    finally:
        loop.close()
        if bar:
            bar.close()
    return rows


def format_optimal(rows: Sequence[dict[str, Any]]) -> str:
    """A plain text table of :func:`optimal_experiment` rows, one block per case (``losses``:
    each simulated run's separation losses)."""
    out: list[str] = []
    cases: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for r in rows:
        cases.setdefault((r["structure"], r["uavs"]), []).append(r)

    def num(x: float | None, fmt: str) -> str:
        return "-" if x is None else format(x, fmt)

    for (s, n), rs in cases.items():
        r0 = rs[0]
        gap = (r0["best_s"] - r0["bound_s"]) / r0["best_s"] if r0["best_s"] else 0.0
        model = r0.get("deconflict")
        out.append(f"{s}, {n} UAVs{', deconflicted (separation model: ' + model + ')' if model else ''}: "
                   f"CP-SAT {r0['status']}, best {r0['best_s']:.2f} s, bound {r0['bound_s']:.2f} s "
                   f"(gap {100 * gap:.2f}%), solved in {r0['solve_s']:.1f} s (limit {r0['time_limit_s']:g} s)")
        out.append(f"  {'strategy':<34} {'makespan s':>10} {'/best':>7} {'/bound':>7} {'losses':>7}")
        for r in rs:
            flag = "" if r["consistent"] else "  BELOW THE BOUND"
            losses = r.get("separation_losses")
            out.append(f"  {r['label']:<34} {num(r['makespan_s'], '.2f'):>10} {num(r['vs_best'], '.3f'):>7} "
                       f"{num(r['vs_bound'], '.3f'):>7} {num(losses, 'g'):>7}{flag}")
        for r in rs:
            if r.get("schedule") is not None:
                out.append("  best schedule found, bricks in the order each UAV places them:")
                out += [f"    UAV {k}: {' '.join(map(str, o))}" for k, o in enumerate(r["schedule"], start=1)]
        sims = [r for r in rs if r["strategy"] != "cp-sat" and r["makespan_s"] is not None]
        if sims:
            b = min(sims, key=lambda r: r["makespan_s"])
            out.append(f"  best strategy: {b['label']}, {b['vs_best']:.3f} x best found, {b['vs_bound']:.3f} x bound")
        out.append("")
    return "\n".join(out).rstrip() + "\n"

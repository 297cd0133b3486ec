"""Monte Carlo experiments of the paper's section VI, spread over worker processes.

Each run is one full mission (the real mission code on virtual time). A row is ``runs``
seeds (0..runs-1), so it is reproducible. Every experiment sends all of its rows' missions
through ONE executor, then splits the summaries back by row: the local process pool
(:class:`ExperimentPool`, the default) or a Dask distributed cluster (:class:`DaskExecutor`,
``pip install 'skymason[dask]'``) for sweeps that outgrow one machine; :func:`open_executor`
makes either. A mission is determined by its :class:`MissionConfig` alone, so the same
seeds give the same results whichever executor ran them, in input order.

Rows report the median and quartiles, and for Table I also the mean with its 95 %
confidence interval (Student t: ``mean +- t(0.975, n-1) s / sqrt(n)``, :func:`mean_ci95`).
:func:`write_table1` / :func:`write_fig11` write them as Markdown, CSV, JSON and a picture.
"""

from __future__ import annotations

import csv
import json
import math
import logging
import os
import re
import statistics
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any, Protocol

from skymason.mission.config import ConfigError, MissionConfig, preset as preset_fields
from skymason.mission.experiment import Experiment

__all__ = ["run_many", "ExperimentPool", "LocalExecutor", "DaskExecutor", "MissionExecutor", "open_executor",
           "ExecutorUnavailableError", "EXECUTORS", "DASK_MISSING", "check_scheduler_address", "Experiment", "table1",
           "run_table1", "fig11", "run_fig11", "partitions",
           "run_partitions", "format_table", "format_rows", "write_table1", "write_fig11", "write_rows",
           "mean_ci95", "t975", "PAPER_TABLE1", "TABLE1_ROWS", "CI_METHOD"]

PAPER_TABLE1 = {
    ("h0", False): (267, 0.60), ("h1", False): (263, 0.62), ("h2", False): (262, 0.62),
    ("h3", False): (249, 0.66), ("h3", True): (169, 0.88),
}
"""Table I of the paper: (execution time s, active ratio)."""

TABLE1_ROWS = (("h0", False), ("h1", False), ("h2", False), ("h3", False), ("h3", True), ("h4", False), ("h4", True))
"""(heuristic, risky) of Table I's rows: the paper's five, then skymason's h4 (critical path first)."""

CI_METHOD = "Student t, two-sided 95 % (mean +- t(0.975, n-1) * s / sqrt(n))"

# ---------------------------------------------------------------------------------------------
# statistics


_T975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262, 10: 2.228,
         11: 2.201, 12: 2.179, 13: 2.160, 14: 2.145, 15: 2.131, 16: 2.120, 17: 2.110, 18: 2.101, 19: 2.093, 20: 2.086,
         21: 2.080, 22: 2.074, 23: 2.069, 24: 2.064, 25: 2.060, 26: 2.056, 27: 2.052, 28: 2.048, 29: 2.045, 30: 2.042,
         40: 2.021, 50: 2.009, 60: 2.000, 80: 1.990, 100: 1.984, 120: 1.980, 200: 1.972, 500: 1.965, 1000: 1.962}
_Z975 = 1.959964


def t975(df: int) -> float:
    """The 0.975 quantile of Student's t with ``df`` degrees of freedom (a table, linear in
    1/df between its entries: within 0.001 of the exact value)."""
    if df < 1:
        raise ValueError("t quantile needs at least one degree of freedom")
    if df in _T975:
        return _T975[df]
    keys = sorted(_T975)
    if df > keys[-1]:
        lo, hi, t_lo, t_hi = keys[-1], math.inf, _T975[keys[-1]], _Z975
    else:
        hi = next(k for k in keys if k > df)
        lo = max(k for k in keys if k < df)
        t_lo, t_hi = _T975[lo], _T975[hi]
    x, x_lo, x_hi = 1.0 / df, 1.0 / lo, (0.0 if hi == math.inf else 1.0 / hi)
    return t_hi + (t_lo - t_hi) * (x - x_hi) / (x_lo - x_hi)


def mean_ci95(xs: Iterable[float]) -> tuple[float | None, float | None, float | None]:
    """(mean, low, high): the mean and its 95 % Student-t confidence interval; the interval
    is ``None`` for fewer than two values, everything ``None`` for none."""
    v = list(xs)
    if not v:
        return None, None, None
    m = statistics.fmean(v)
    if len(v) < 2:
        return m, None, None
    half = t975(len(v) - 1) * statistics.stdev(v) / math.sqrt(len(v))
    return m, m - half, m + half


def _quartiles(xs: Iterable[float]) -> tuple[float, float, float]:
    v = sorted(xs)
    if len(v) < 2:
        return (v[0], v[0], v[0]) if v else (float("nan"),) * 3
    q = statistics.quantiles(v, n=4)
    return q[0], statistics.median(v), q[2]


def _r(x: float | None, nd: int) -> float | None:
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else round(x, nd)


# ---------------------------------------------------------------------------------------------
# running missions


def _run_chunk(cfgs: Sequence[MissionConfig]) -> list[dict[str, Any]]:
    from skymason.mission.runner import simulate
    from skymason.mission.virtual_time import VirtualTimeLoop

    loop = VirtualTimeLoop()
    try:
        return [simulate(c, loop=loop).summary() for c in cfgs]
    finally:
        loop.close()


def _default_jobs() -> int:
    try:
        return len(os.sched_getaffinity(0)) or 1
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


class MissionExecutor(Protocol):
    """What :func:`run_many` needs of an executor: ``jobs`` (how many missions run at once,
    to size the chunks) and an ordered ``map``. Opened once per experiment (``with``) and
    reused by every row."""

    jobs: int

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[Any]: ...


class ExperimentPool:
    """The local executor (the default): the worker processes of one experiment, reused by
    every :func:`run_many` call made with it. ``jobs`` = 1 runs the missions in this process (no pool); ``None``/0 = every
    core this process may use. A context manager::

        with ExperimentPool(jobs) as pool:
            a = run_many(cfgs_a, pool=pool)
            b = run_many(cfgs_b, pool=pool)
    """

    kind = "local"

    def __init__(self, jobs: int | None = None) -> None:
        self.jobs = jobs or _default_jobs()
        if self.jobs < 1:
            raise ValueError("jobs must be >= 1")
        self._executor: Executor | None = None

    def __enter__(self) -> ExperimentPool:
        if self.jobs > 1 and self._executor is None:
            import skymason.mission.runner  # noqa: F401  (imported once here, inherited by forked workers)

            self._executor = ProcessPoolExecutor(max_workers=self.jobs)
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._executor is not None:
            self._executor.shutdown(wait=True, cancel_futures=True)
            self._executor = None

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[Any]:
        """``fn`` over ``items``, results in order (in workers, or here when jobs = 1)."""
        if self.jobs == 1:
            return map(fn, items)
        if self._executor is None:
            raise RuntimeError("ExperimentPool used outside its `with` block")
        return self._executor.map(fn, items)


LocalExecutor = ExperimentPool
"""The local process pool under its executor name (``--executor local``)."""

EXECUTORS = ("local", "dask")
"""The executors of :func:`open_executor` (``skymason experiment --executor``)."""

DASK_MISSING = "--executor dask needs Dask distributed, which is not installed: pip install 'skymason[dask]'"


class ExecutorUnavailableError(ConfigError, ImportError):
    """The executor asked for needs a package that is not installed (Dask distributed)."""


def _import_distributed() -> Any:
    try:
        import distributed
    except ImportError as exc:
        raise ExecutorUnavailableError(DASK_MISSING) from exc
    return distributed


_SCHEDULER = re.compile(r"tcp://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9][A-Za-z0-9.-]*):([0-9]{1,5})")


def check_scheduler_address(address: str) -> str:
    """``address`` if it is a Dask scheduler's ``tcp://HOST:PORT``, else :class:`ConfigError`."""
    m = _SCHEDULER.fullmatch(address)
    if m is None or not 1 <= int(m.group(2)) <= 65535:
        shown = address if len(address) <= 80 else address[:77] + "..."
        raise ConfigError(f"--scheduler {shown!r}: expected a Dask scheduler address tcp://HOST:PORT, "
                          f"e.g. tcp://10.0.0.5:8786")
    return address


class DaskExecutor:
    """Dask distributed as the executor of one experiment (``--executor dask``).

    Why Dask rather than Ray: ``distributed`` is pure-Python wheels on PyPI (a quick optional
    extra, nothing native to build), it gives a real multi-machine scheduler and a
    :class:`distributed.LocalCluster` for tests on one machine, and ``Client.map`` over
    independent, seeded missions is exactly our workload (no actors or shared state needed).

    With ``scheduler`` (``tcp://HOST:PORT``) it connects to a running Dask scheduler, whose
    workers must have skymason installed (same version); ``jobs`` is then the workers'
    thread count, read when connecting. Without it, a :class:`distributed.LocalCluster` of
    ``jobs`` worker processes (1 thread each; ``None``/0 = every core) bound to 127.0.0.1
    only, no dashboard, closed on exit. Results come back in input order, each computed by
    the same code from the same config as locally, so they are identical.
    """

    kind = "dask"

    def __init__(self, jobs: int | None = None, scheduler: str | None = None, *,
                 connect_timeout_s: float = 10.0) -> None:
        self._distributed = _import_distributed()
        self.scheduler = None if scheduler is None else check_scheduler_address(scheduler)
        self.jobs = jobs or _default_jobs()
        if self.jobs < 1:
            raise ValueError("jobs must be >= 1")
        self.connect_timeout_s = connect_timeout_s
        self._cluster: Any = None
        self._client: Any = None

    def __enter__(self) -> DaskExecutor:
        if self._client is not None:
            return self
        d = self._distributed
        try:
            if self.scheduler is None:
                self._cluster = d.LocalCluster(n_workers=self.jobs, threads_per_worker=1, processes=True,
                                               host="127.0.0.1", scheduler_port=0, dashboard_address=None,
                                               scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                                               silence_logs=logging.ERROR)
                self._client = d.Client(self._cluster, set_as_default=False)
            else:
                try:
                    self._client = d.Client(self.scheduler, timeout=f"{self.connect_timeout_s}s",
                                            set_as_default=False)
                except (OSError, TimeoutError) as exc:
                    raise ConfigError(f"--scheduler {self.scheduler}: cannot connect to a Dask scheduler "
                                      f"({type(exc).__name__}: {exc})") from None
                self.jobs = max(1, sum(self._client.nthreads().values()))
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[Any]:
        """``fn`` over ``items`` on the cluster's workers, results in input order."""
        if self._client is None:
            raise RuntimeError("DaskExecutor used outside its `with` block")
        futures = self._client.map(fn, list(items), pure=False)
        return self._in_order(futures)

    def _in_order(self, futures: list[Any]) -> Iterator[Any]:
        try:
            for f in futures:
                yield f.result()
        finally:  # what is left (an error, or the caller stopped reading) is not computed for nothing
            if self._client is not None:
                self._client.cancel(futures)


def open_executor(kind: str = "local", jobs: int | None = None,
                  scheduler: str | None = None) -> ExperimentPool | DaskExecutor:
    """The executor ``kind`` (one of :data:`EXECUTORS`), to be used as a context manager once
    per experiment. ``scheduler`` is for ``dask`` only (see :class:`DaskExecutor`)."""
    if kind not in EXECUTORS:
        raise ConfigError(f"--executor {kind!r}: expected one of {', '.join(EXECUTORS)}")
    if kind == "local":
        if scheduler is not None:
            raise ConfigError("--scheduler needs --executor dask")
        return ExperimentPool(jobs)
    return DaskExecutor(jobs, scheduler)


def run_many(cfgs: Sequence[MissionConfig], *, jobs: int | None = None, pool: MissionExecutor | None = None,
             progress: bool = False, desc: str = "missions") -> list[dict[str, Any]]:
    """Run every config (one mission each) and return their summaries in order.

    With ``pool`` (an open executor: :class:`ExperimentPool` or :class:`DaskExecutor`), its
    workers run them (and ``jobs`` is ignored); otherwise a local pool of ``jobs`` workers
    (default: all cores) is made for this call only. The summaries do not depend on the
    executor: each is a function of its config."""
    if pool is None:
        with ExperimentPool(jobs) as own:
            return run_many(cfgs, pool=own, progress=progress, desc=desc)
    cfgs = list(cfgs)
    n_jobs = pool.jobs
    chunk = max(1, min(25, len(cfgs) // (n_jobs * 8) or 1))
    chunks = [cfgs[i:i + chunk] for i in range(0, len(cfgs), chunk)]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(cfgs), desc=desc, unit="mission", leave=False)
    out: list[dict[str, Any]] = []
    try:
        for c, res in zip(chunks, pool.map(_run_chunk, chunks)):
            out.extend(res)
            if bar:
                bar.update(len(c))
    finally:
        if bar:
            bar.close()
    return out


def _run_rows(row_cfgs: Sequence[Sequence[MissionConfig]], jobs: int | None, pool: MissionExecutor | None,
              progress: bool, desc: str) -> list[list[dict[str, Any]]]:
    """Every row's missions in one :func:`run_many` call (one pool); the summaries split by row."""
    flat = [c for cfgs in row_cfgs for c in cfgs]
    if pool is None:
        with ExperimentPool(jobs) as own:
            res = run_many(flat, pool=own, progress=progress, desc=desc)
    else:
        res = run_many(flat, pool=pool, progress=progress, desc=desc)
    out, i = [], 0
    for cfgs in row_cfgs:
        out.append(res[i:i + len(cfgs)])
        i += len(cfgs)
    return out


def _base_config(structure: str, uavs: int, fail_prob: float, preset: str | None, profile: Any = None,
                 **over: Any) -> MissionConfig:
    """The config every row starts from: the defaults, then ``preset``'s fields, then ``over``
    (the options given), each winning over the one before; then a duration ``profile``'s
    durations (:class:`~skymason.mission.duration_profile.DurationProfile`), if one is given."""
    # the tables of section VI do not report separation: their Monte Carlo runs do not watch it
    kw: dict[str, Any] = dict(structure=structure, uavs=uavs, fail_prob=fail_prob, watch_separation=False)
    if preset is not None:
        kw.update(preset_fields(preset))
    kw.update({k: v for k, v in over.items() if v is not None})
    cfg = MissionConfig(**kw)
    if profile is not None:
        cfg = profile.apply(cfg)
    cfg.validate()
    return cfg


def _config_doc(cfg: MissionConfig, drop: Iterable[str]) -> dict[str, Any]:
    """The fields of ``cfg`` that every row shares (JSON-ready)."""
    d = asdict(cfg)
    for k in ("seed", *drop):
        d.pop(k, None)
    doc: dict[str, Any] = json.loads(json.dumps(d, default=str))
    return doc


def _samples(res: Sequence[dict[str, Any]]) -> dict[str, list[Any]]:
    return {
        "makespan_s": [r["makespan_s"] if r["complete"] else None for r in res],
        "active_ratio": [r["active_ratio"] for r in res],
        "reallocations": [r["reallocations"] for r in res],
        "dropped_bricks": [r["dropped_bricks"] for r in res],
        "lower_bound_s": [r["lower_bound_s"] for r in res],
    }


def _done(values: Iterable[Any]) -> list[float]:
    return [v for v in values if v is not None]


# ---------------------------------------------------------------------------------------------
# Table I


def _paper_setting(structure: str, uavs: int) -> bool:
    return structure == "icuas2020" and uavs == 3


def run_table1(structure: str = "icuas2020", *, uavs: int = 3, runs: int = 100, fail_prob: float = 0.25,
               preset: str | None = None, jobs: int | None = None, pool: MissionExecutor | None = None,
               progress: bool = False, profile: Any = None) -> Experiment:
    """The rows of Table I (:data:`TABLE1_ROWS`), all missions through one worker pool.

    ``preset`` applies :func:`skymason.mission.config.preset`'s fields to every row's config (each
    row's own heuristic and risky setting still win). The paper's figures are columns of
    the rows only on the paper's wall (icuas2020) with 3 UAVs."""
    base = _base_config(structure, uavs, fail_prob, preset, profile, strategy="centralized")
    row_cfgs = [[replace(base, heuristic=h, risky=risky, seed=s) for s in range(runs)] for h, risky in TABLE1_ROWS]
    results = _run_rows(row_cfgs, jobs, pool, progress, "table1")
    paper_cols = _paper_setting(structure, uavs)
    rows, samples = [], []
    for (h, risky), res in zip(TABLE1_ROWS, results):
        smp = _samples(res)
        mk = _done(smp["makespan_s"])
        smp["makespan_over_bound"] = _over_bound(res)
        ratio = _done(smp["makespan_over_bound"])
        mk_m, mk_lo, mk_hi = mean_ci95(mk)
        ar_m, ar_lo, ar_hi = mean_ci95(smp["active_ratio"])
        mq = _quartiles(mk)
        aq = _quartiles(smp["active_ratio"])
        row: dict[str, Any] = {
            "heuristic": h, "risky": risky, "runs": len(res), "complete": len(mk),
            "makespan_mean_s": _r(mk_m, 2), "makespan_median_s": _r(mq[1], 1),
            "makespan_ci95_low_s": _r(mk_lo, 2), "makespan_ci95_high_s": _r(mk_hi, 2),
            "makespan_q1_s": _r(mq[0], 1), "makespan_q3_s": _r(mq[2], 1),
            "active_ratio_mean": _r(ar_m, 4), "active_ratio_median": _r(aq[1], 4),
            "active_ratio_ci95_low": _r(ar_lo, 4), "active_ratio_ci95_high": _r(ar_hi, 4),
            "active_ratio_q1": _r(aq[0], 4), "active_ratio_q3": _r(aq[2], 4),
            "makespan_over_bound_median": _r(statistics.median(ratio), 3) if ratio else None,
            "lower_bound_median_s": _r(statistics.median(smp["lower_bound_s"]), 1),
            "expected_lower_bound_s": _r(res[0]["expected_lower_bound_s"], 1) if res else None,
        }
        if paper_cols:
            paper = PAPER_TABLE1.get((h, risky))
            row["paper_makespan_s"] = paper[0] if paper else None
            row["paper_active_ratio"] = paper[1] if paper else None
        rows.append(row)
        samples.append(smp)
    settings = {"structure": structure, "uavs": uavs, "runs": runs, "seeds": [0, runs - 1], "fail_prob": fail_prob,
                "preset": preset, "strategy": "centralized", "ci": CI_METHOD,
                "config": _config_doc(base, ("heuristic", "risky"))}
    return Experiment("table1", settings, rows, samples)


def table1(structure: str = "icuas2020", *, uavs: int = 3, runs: int = 100, fail_prob: float = 0.25,
           preset: str | None = None, jobs: int | None = None, pool: MissionExecutor | None = None,
           progress: bool = False) -> list[dict[str, Any]]:
    """The rows of Table I (see :func:`run_table1`)."""
    return run_table1(structure, uavs=uavs, runs=runs, fail_prob=fail_prob, preset=preset, jobs=jobs, pool=pool,
                      progress=progress).rows


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f}%"


def _s(x: float | None) -> str:
    return "-" if x is None else f"{x:.1f}"


def _ci(lo: float | None, hi: float | None, pct: bool = False) -> str:
    if lo is None or hi is None:
        return "[-]"
    return f"[{100 * lo:.1f}-{100 * hi:.1f}]" if pct else f"[{lo:.1f}-{hi:.1f}]"


def _risky(r: dict[str, Any]) -> str:
    return "yes" if r["risky"] else "no"


def _paper(r: dict[str, Any]) -> str:
    if r.get("paper_makespan_s") is None:
        return "-"
    return f"{r['paper_makespan_s']} s, {100 * r['paper_active_ratio']:.0f}%"


def format_table(rows: list[dict[str, Any]]) -> str:
    """Table I as plain text."""
    paper = "paper_makespan_s" in rows[0]
    head = (f"{'heuristic':<9}  {'risky':<5}  {'complete':>8}  {'execution time s: mean [95% CI]':<31}  {'median':>6}  "
            f"{'active ratio: mean [95% CI]':<27}  {'median':>6}  {'time/bound':>10}" + ("  paper" if paper else ""))
    lines = [head, "-" * len(head) + ("-----" if paper else "")]
    for r in rows:
        t = f"{_s(r['makespan_mean_s'])} {_ci(r['makespan_ci95_low_s'], r['makespan_ci95_high_s'])}"
        a = f"{_pct(r['active_ratio_mean'])} {_ci(r['active_ratio_ci95_low'], r['active_ratio_ci95_high'], True)}"
        b = "-" if r["makespan_over_bound_median"] is None else f"{r['makespan_over_bound_median']:.3f}"
        lines.append(f"{r['heuristic']:<9}  {_risky(r):<5}  {r['complete']:>4}/{r['runs']:<3}  {t:<31}  "
                     f"{_s(r['makespan_median_s']):>6}  {a:<27}  {_pct(r['active_ratio_median']):>6}  {b:>10}"
                     + (f"  {_paper(r)}" if paper else ""))
    r0 = rows[0]
    lines.append(f"95% CI: Student t; execution time over the complete runs; time/bound: median of makespan / that "
                 f"run's hindsight lower bound; expected-duration lower bound {r0['expected_lower_bound_s']} s; "
                 f"{r0['runs']} runs per row, seeds 0..{r0['runs'] - 1}")
    return "\n".join(lines)


TABLE1_CSV = ["heuristic", "risky", "runs", "complete", "makespan_mean_s", "makespan_median_s", "makespan_ci95_low_s",
              "makespan_ci95_high_s", "makespan_q1_s", "makespan_q3_s", "active_ratio_mean", "active_ratio_median",
              "active_ratio_ci95_low", "active_ratio_ci95_high", "active_ratio_q1", "active_ratio_q3",
              "makespan_over_bound_median", "lower_bound_median_s", "expected_lower_bound_s"]


def _json_text(doc: dict[str, Any]) -> str:
    """``doc`` as JSON, one line per row and per row's samples (readable, still small)."""
    parts = []
    for k, v in doc.items():
        if isinstance(v, list):
            inner = ",\n  ".join(json.dumps(x) for x in v)
            parts.append(f" {json.dumps(k)}: [\n  {inner}\n ]" if v else f" {json.dumps(k)}: []")
        else:
            parts.append(f" {json.dumps(k)}: {json.dumps(v)}")
    return "{\n" + ",\n".join(parts) + "\n}\n"


def _csv(path: Path, rows: list[dict[str, Any]], cols: list[str]) -> None:
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for r in rows:
            w.writerow(["" if r.get(c) is None else r[c] for c in cols])


def _table1_markdown(exp: Experiment) -> str:
    st = exp.settings
    paper = "paper_makespan_s" in exp.rows[0]
    caption = (f"**Table I** (reproduced): centralized strategy on `{st['structure']}` with {st['uavs']} UAVs, "
               f"failure probability {st['fail_prob']}, {st['runs']} runs per row (seeds 0..{st['runs'] - 1})"
               f"{', preset `' + st['preset'] + '`' if st['preset'] else ''}. Mean, median and the 95 % confidence "
               f"interval of the mean (Student t: mean ± t(0.975, n−1)·s/√n) of the global execution time (over the "
               f"complete runs) and of the average active ratio; time/bound: median over the runs of the makespan "
               f"divided by that run's hindsight lower bound (≥ 1)."
               + (" Paper: Umili et al., ICUAS 2020, Table I." if paper else ""))
    cols = ["Heuristic", "Risky", "Complete", "Time mean [95 % CI], s", "Time median, s",
            "Active ratio mean [95 % CI]", "Active ratio median", "Time / bound (median)"]
    if paper:
        cols += ["Paper time, s", "Paper active ratio"]
    lines = [caption, "", "| " + " | ".join(cols) + " |", "|" + "|".join(["---"] * 2 + ["---:"] * (len(cols) - 2)) + "|"]
    for r in exp.rows:
        cells = [r["heuristic"], _risky(r), f"{r['complete']}/{r['runs']}",
                 f"{_s(r['makespan_mean_s'])} {_ci(r['makespan_ci95_low_s'], r['makespan_ci95_high_s'])}",
                 _s(r["makespan_median_s"]),
                 f"{_pct(r['active_ratio_mean'])} {_ci(r['active_ratio_ci95_low'], r['active_ratio_ci95_high'], True)}",
                 _pct(r["active_ratio_median"]),
                 "-" if r["makespan_over_bound_median"] is None else f"{r['makespan_over_bound_median']:.3f}"]
        if paper:
            cells += ["-" if r["paper_makespan_s"] is None else str(r["paper_makespan_s"]),
                      "-" if r["paper_active_ratio"] is None else f"{100 * r['paper_active_ratio']:.0f}%"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_table1(exp: Experiment, out_dir: str | Path) -> list[Path]:
    """Write ``table1.md``, ``table1.csv``, ``table1.json`` and ``table1.png`` into ``out_dir``
    (created if needed); returns their paths."""
    from skymason.mission.plots import plot_table1

    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    md, cs, js, png = (d / f"table1.{e}" for e in ("md", "csv", "json", "png"))
    md.write_text(_table1_markdown(exp), encoding="utf-8")
    cols = TABLE1_CSV + (["paper_makespan_s", "paper_active_ratio"] if "paper_makespan_s" in exp.rows[0] else [])
    _csv(cs, exp.rows, cols)
    js.write_text(_json_text(exp.to_json()), encoding="utf-8")
    plot_table1(exp, png)
    return [md, cs, js, png]


# ---------------------------------------------------------------------------------------------
# Fig. 11 and the partitions


_METRICS = (("makespan", "makespan_s", "_s", 1), ("active_ratio", "active_ratio", "", 4),
            ("reallocations", "reallocations", "", 2), ("dropped", "dropped_bricks", "", 2))
"""(row key prefix, sample name, unit suffix, digits) of the Fig. 11 metrics."""


def _over_bound(res: Sequence[dict[str, Any]]) -> list[float | None]:
    """Per run: makespan over that run's hindsight lower bound (>= 1), ``None`` if incomplete."""
    return [round(r["makespan_s"] / r["lower_bound_s"], 4) if r["complete"] and r["lower_bound_s"] > 0 else None
            for r in res]


def _summ(res: list[dict[str, Any]]) -> tuple[dict[str, Any], dict[str, list[Any]]]:
    smp = _samples(res)
    smp["makespan_over_bound"] = _over_bound(res)
    ratio = _done(smp["makespan_over_bound"])
    row: dict[str, Any] = {"runs": len(res), "complete": sum(1 for r in res if r["complete"]),
                           "makespan_over_bound_median": _r(statistics.median(ratio), 3) if ratio else None}
    for key, name, unit, nd in _METRICS:
        v = _done(smp[name])
        q = _quartiles(v)
        row[f"{key}_mean{unit}"] = _r(statistics.fmean(v), nd) if v else None
        row[f"{key}_median{unit}"] = _r(q[1], nd)
        row[f"{key}_q1{unit}"] = _r(q[0], nd)
        row[f"{key}_q3{unit}"] = _r(q[2], nd)
    return row, smp


def run_fig11(structure: str = "icuas2020", *, uavs: int = 3, runs: int = 100, fail_prob: float = 0.25,
              thresholds: Sequence[float] = tuple(range(1, 11)), partition: str = "metis", policy: str | None = None,
              takeover: str | None = None, preset: str | None = None, jobs: int | None = None,
              pool: MissionExecutor | None = None, progress: bool = False, profile: Any = None) -> Experiment:
    """Fig. 11: the communication-less strategy for re-allocation thresholds 1..10 s, all
    missions through one worker pool. ``policy``/``takeover`` default to ``preset``'s, else
    uniform/threshold (the paper's)."""
    base = _base_config(structure, uavs, fail_prob, preset, profile, strategy="decentralized", partition=partition,
                        policy=policy, takeover=takeover)
    row_cfgs = [[replace(base, threshold_s=float(th), seed=s) for s in range(runs)] for th in thresholds]
    results = _run_rows(row_cfgs, jobs, pool, progress, "fig11")
    rows, samples = [], []
    for th, res in zip(thresholds, results):
        row, smp = _summ(res)
        rows.append({"threshold_s": float(th), **row})
        samples.append(smp)
    settings = {"structure": structure, "uavs": uavs, "runs": runs, "seeds": [0, runs - 1], "fail_prob": fail_prob,
                "preset": preset, "strategy": "decentralized", "partition": partition, "policy": base.policy,
                "takeover": base.takeover, "thresholds_s": [float(t) for t in thresholds],
                "config": _config_doc(base, ("threshold_s",))}
    return Experiment("fig11", settings, rows, samples)


def fig11(structure: str = "icuas2020", *, uavs: int = 3, runs: int = 100, fail_prob: float = 0.25,
          thresholds: Sequence[float] = tuple(range(1, 11)), partition: str = "metis", policy: str | None = None,
          takeover: str | None = None, preset: str | None = None, jobs: int | None = None,
          pool: MissionExecutor | None = None, progress: bool = False) -> list[dict[str, Any]]:
    """The rows of Fig. 11 (see :func:`run_fig11`)."""
    return run_fig11(structure, uavs=uavs, runs=runs, fail_prob=fail_prob, thresholds=thresholds, partition=partition,
                     policy=policy, takeover=takeover, preset=preset, jobs=jobs, pool=pool, progress=progress).rows


def run_partitions(structure: str = "icuas2020", *, uavs: int = 3, runs: int = 100, fail_prob: float = 0.25,
                   methods: Sequence[str] = ("metis", "columns", "layered", "sparse"), threshold_s: float = 5.0,
                   takeover: str | None = None, preset: str | None = None, jobs: int | None = None,
                   pool: MissionExecutor | None = None, progress: bool = False, profile: Any = None) -> Experiment:
    """Offline partitions compared (Fig. 7 cases): eq. 10 and the makespan they lead to."""
    from skymason.planner.assembly_graph import AssemblyGraph
    from skymason.planner.durations import DurationModel
    from skymason.planner.library import load_structure
    from skymason.planner.partition import interdependencies, make_partition

    base = _base_config(structure, uavs, fail_prob, preset, profile, strategy="decentralized", takeover=takeover,
                        threshold_s=threshold_s)
    g = AssemblyGraph(load_structure(structure))
    model = DurationModel(fail_prob=fail_prob)
    reps = [interdependencies(g, make_partition(m, g, model, uavs), model) for m in methods]
    row_cfgs = [[replace(base, partition=m, seed=s) for s in range(runs)] for m in methods]
    results = _run_rows(row_cfgs, jobs, pool, progress, "partitions")
    rows, samples = [], []
    for m, rep, res in zip(methods, reps, results):
        row, smp = _summ(res)
        rows.append({"partition": m, "eq10": rep.eq10, "direct": rep.direct, "indirect": rep.indirect,
                     "imbalance": round(rep.imbalance, 3), **row})
        samples.append(smp)
    settings = {"structure": structure, "uavs": uavs, "runs": runs, "seeds": [0, runs - 1], "fail_prob": fail_prob,
                "preset": preset, "strategy": "decentralized", "threshold_s": base.threshold_s,
                "takeover": base.takeover, "methods": list(methods), "config": _config_doc(base, ("partition",))}
    return Experiment("partitions", settings, rows, samples)


def partitions(structure: str = "icuas2020", *, uavs: int = 3, runs: int = 100, fail_prob: float = 0.25,
               methods: Sequence[str] = ("metis", "columns", "layered", "sparse"), threshold_s: float = 5.0,
               takeover: str | None = None, preset: str | None = None, jobs: int | None = None,
               pool: MissionExecutor | None = None, progress: bool = False) -> list[dict[str, Any]]:
    """The rows of the partition comparison (see :func:`run_partitions`)."""
    return run_partitions(structure, uavs=uavs, runs=runs, fail_prob=fail_prob, methods=methods,
                          threshold_s=threshold_s, takeover=takeover, preset=preset, jobs=jobs, pool=pool,
                          progress=progress).rows


_ROW_COLS = ["makespan_median_s", "makespan_q1_s", "makespan_q3_s", "active_ratio_median", "reallocations_mean",
             "dropped_mean", "makespan_over_bound_median", "complete"]


def format_rows(rows: list[dict[str, Any]], first: str) -> str:
    """A plain table of Fig. 11 / partition rows."""
    cols = [first] + [c for c in ("eq10", "direct", "indirect", "imbalance") if c in rows[0]] + _ROW_COLS
    head = "  ".join(f"{c:>{max(len(c), 8)}}" for c in cols)
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append("  ".join(f"{'-' if r[c] is None else r[c]!s:>{max(len(c), 8)}}" for c in cols))
    return "\n".join(lines)


def _row_csv_cols(rows: list[dict[str, Any]], first: str) -> list[str]:
    cols = [first] + [c for c in ("eq10", "direct", "indirect", "imbalance") if c in rows[0]] + [
        "runs", "complete", "makespan_over_bound_median"]
    for key, _, unit, _ in _METRICS:
        cols += [f"{key}_{s}{unit}" for s in ("mean", "median", "q1", "q3")]
    return cols


def write_rows(exp: Experiment, out_dir: str | Path, first: str) -> list[Path]:
    """Write ``<name>.csv`` and ``<name>.json`` of a Fig. 11 / partitions experiment."""
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    cs, js = d / f"{exp.name}.csv", d / f"{exp.name}.json"
    _csv(cs, exp.rows, _row_csv_cols(exp.rows, first))
    js.write_text(_json_text(exp.to_json()), encoding="utf-8")
    return [cs, js]


def write_fig11(exp: Experiment, out_dir: str | Path) -> list[Path]:
    """Write ``fig11.png`` (the four box plots of the paper's Fig. 11), ``fig11.csv`` and
    ``fig11.json`` into ``out_dir`` (created if needed); returns their paths."""
    from skymason.mission.plots import plot_fig11

    paths = write_rows(exp, out_dir, "threshold_s")
    png = Path(out_dir) / "fig11.png"
    plot_fig11(exp, png)
    return [png, *paths]

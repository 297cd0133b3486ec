"""Pictures of experiments and missions (matplotlib, Agg; no pyplot state: every figure is a
:class:`matplotlib.figure.Figure` of its own, written to a file and dropped).

* :func:`plot_table1`: box plots of Table I's rows (execution time, active ratio), the
  paper's figures marked;
* :func:`plot_fig11`: the four box plots of the paper's Fig. 11 against the threshold;
* :func:`plot_mission`: one mission, a Gantt chart of the UAVs' states over the wall with
  every brick coloured by the time it was placed.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from skymason.mission.metrics import STATES, MissionResult, UavStats

if TYPE_CHECKING:
    from matplotlib.artist import Artist
    from matplotlib.figure import Figure

    from skymason.mission.experiment import Experiment
    from skymason.planner.structure import Structure

__all__ = ["plot_table1", "plot_fig11", "plot_mission", "timeline_bars", "placement_times", "STATE_COLOURS"]

STATE_COLOURS = {"flying": "#4c8fd6", "picking": "#f0a23b", "placing": "#2e9e4f", "holding": "#9a6cc9",
                 "waiting": "#c9c9c9", "lost": "#d62728"}
"""Bar colour of each UAV state (:data:`skymason.mission.metrics.STATES`) in the Gantt chart."""

PAPER_MARK: dict[str, Any] = dict(marker="D", color="#d62728", markersize=8, linestyle="none", markeredgecolor="black", zorder=5)
MEAN_MARK: dict[str, Any] = dict(marker="^", markerfacecolor="white", markeredgecolor="black", markersize=6)
MEDIAN_LINE: dict[str, Any] = dict(color="#d62728", linewidth=1.6)  # the paper's boxes: "the red line indicates the median value"


def _figure(**kw: Any) -> Figure:
    from matplotlib.figure import Figure

    return Figure(**kw)


def _save(fig: Figure, path: str | Path, dpi: int = 130) -> Path:
    out = Path(path)
    fig.savefig(out, dpi=dpi)
    fig.clear()
    return out


def _box(ax: Any, data: Sequence[Sequence[float]], positions: Sequence[float], width: float = 0.6) -> None:
    """A box plot of ``data``, one box per position (an empty sample draws nothing)."""
    keep = [(p, list(d)) for p, d in zip(positions, data) if len(d)]
    if not keep:
        return
    ax.boxplot([d for _, d in keep], positions=[p for p, _ in keep], widths=width, showmeans=True,
               meanprops=MEAN_MARK, medianprops=MEDIAN_LINE, patch_artist=True,
               boxprops=dict(facecolor="#dbe7f5", edgecolor="#33415c"),
               flierprops=dict(marker="o", markersize=3, markerfacecolor="none", markeredgecolor="#555555"))


def _legend_handles(paper: bool) -> list[Artist]:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    h: list[Artist] = [Patch(facecolor="#dbe7f5", edgecolor="#33415c", label="box: quartiles, whiskers: 1.5 IQR, circles: outliers"),
         Line2D([], [], **MEDIAN_LINE, label="median"), Line2D([], [], linestyle="none", **MEAN_MARK, label="mean")]
    if paper:
        h.append(Line2D([], [], **PAPER_MARK, label="paper, Table I"))
    return h


def plot_table1(exp: Experiment, path: str | Path) -> Path:
    """Box plots of the execution time and of the active ratio, one box per row of Table I,
    side by side, the paper's value of each row marked. Writes ``path`` (PNG)."""
    rows, st = exp.rows, exp.settings
    labels = [f"{r['heuristic']}\n{'risky' if r['risky'] else 'cautious'}" for r in rows]
    pos = list(range(1, len(rows) + 1))
    paper = "paper_makespan_s" in rows[0]
    fig = _figure(figsize=(13, 5.6), layout="constrained")
    ax_t, ax_a = fig.subplots(1, 2)
    _box(ax_t, [[x for x in s["makespan_s"] if x is not None] for s in exp.samples], pos)
    _box(ax_a, [[100 * x for x in s["active_ratio"]] for s in exp.samples], pos)
    if paper:
        pp = [(p, r["paper_makespan_s"], 100 * r["paper_active_ratio"]) for p, r in zip(pos, rows)
              if r["paper_makespan_s"] is not None]
        ax_t.plot([p for p, _, _ in pp], [t for _, t, _ in pp], **PAPER_MARK)
        ax_a.plot([p for p, _, _ in pp], [a for _, _, a in pp], **PAPER_MARK)
    lb = rows[0].get("expected_lower_bound_s")
    if lb:
        ax_t.axhline(lb, color="#555555", linestyle=":", linewidth=1.2)
        ax_t.annotate(f"lower bound of the expected makespan {lb:.0f} s", (0.5, lb), xytext=(0, 3),
                      textcoords="offset points", fontsize=8, color="#555555")
    for ax in (ax_t, ax_a):
        ax.set_xticks(pos, labels)
        ax.set_xlim(0.4, len(rows) + 0.6)
        ax.set_xlabel("heuristic, allocation (cautious = no risky allocations)")
        ax.grid(axis="y", alpha=0.3)
    ax_t.set_ylabel("global execution time, s")
    ax_t.set_title("global execution time (complete runs)")
    ax_a.set_ylabel("average active ratio, %")
    ax_a.set_title("average active ratio")
    fig.legend(handles=_legend_handles(paper), loc="outside lower center", ncols=4, fontsize=9, frameon=False)
    fig.suptitle(f"Table I, centralized strategy: {st['structure']}, {st['uavs']} UAVs, failure probability "
                 f"{st['fail_prob']}, {st['runs']} runs per row{', preset ' + st['preset'] if st.get('preset') else ''}")
    return _save(fig, path)


_FIG11_PANELS = (("makespan_s", "global execution time", "s", 1.0), ("active_ratio", "average active ratio", "%", 100.0),
                 ("reallocations", "emergent re-allocations", "count per run", 1.0),
                 ("dropped_bricks", "dropped bricks", "count per run", 1.0))


def plot_fig11(exp: Experiment, path: str | Path) -> Path:
    """The paper's Fig. 11: four box plots (global execution time, average active ratio,
    emergent re-allocations, dropped bricks) against the re-allocation threshold, each box
    over the runs. Writes ``path`` (PNG)."""
    st = exp.settings
    th = [r["threshold_s"] for r in exp.rows]
    pos = list(range(1, len(th) + 1))
    fig = _figure(figsize=(12, 9), layout="constrained")
    axes = fig.subplots(2, 2).ravel()
    for ax, (name, title, unit, k) in zip(axes, _FIG11_PANELS):
        _box(ax, [[k * x for x in s[name] if x is not None] for s in exp.samples], pos)
        ax.set_xticks(pos, [f"{t:g}" for t in th])
        ax.set_xlim(0.4, len(th) + 0.6)
        ax.set_xlabel("re-allocation threshold, s")
        ax.set_ylabel(f"{title}, {unit}")
        ax.set_title(title + (" (complete runs)" if name == "makespan_s" else ""))
        ax.grid(axis="y", alpha=0.3)
    fig.legend(handles=_legend_handles(False), loc="outside lower center", ncols=3, fontsize=9, frameon=False)
    fig.suptitle(f"Fig. 11, communication-less strategy: {st['structure']}, {st['uavs']} UAVs, "
                 f"{st['runs']} runs per threshold\n{st['partition']} partition, {st['policy']} policy, "
                 f"{st['takeover']} takeover, failure probability {st['fail_prob']}"
                 f"{', preset ' + st['preset'] if st.get('preset') else ''}")
    return _save(fig, path)


# ---------------------------------------------------------------------------------------------
# one mission


def timeline_bars(per_uav: Sequence[UavStats]) -> dict[int, dict[str, list[tuple[float, float]]]]:
    """The Gantt bars of a mission: UAV -> state -> ``(start_s, duration_s)`` of every span of
    its timeline in that state (states in :data:`~skymason.mission.metrics.STATES` order; empty ones
    left out)."""
    out: dict[int, dict[str, list[tuple[float, float]]]] = {}
    for u in per_uav:
        bars: dict[str, list[tuple[float, float]]] = {s: [] for s in STATES}
        for sp in u.timeline:
            bars.setdefault(sp.state, []).append((sp.start_s, sp.end_s - sp.start_s))
        out[u.uav] = {s: b for s, b in bars.items() if b}
    return out


def placement_times(events: Iterable[Mapping[str, Any]]) -> tuple[dict[int, tuple[float, int | None]], set[int]]:
    """From an event log: brick -> (time of its first ``place_ok``, UAV that placed it), and
    the bricks already on the wall when the mission started."""
    placed: dict[int, tuple[float, int | None]] = {}
    already: set[int] = set()
    for e in events:
        if e.get("event") == "place_ok" and e.get("brick") is not None and e["brick"] not in placed:
            placed[e["brick"]] = (float(e["t"]), e.get("uav"))
        elif e.get("event") == "mission_start":
            already.update(e.get("already_placed") or ())
    return placed, already


def _mission_end(result: MissionResult, events: Sequence[Mapping[str, Any]]) -> float:
    ends = [sp.end_s for u in result.per_uav for sp in u.timeline]
    ends += [float(e["t"]) for e in events if e.get("event") == "mission_end"]
    if result.makespan_s is not None:
        ends.append(result.makespan_s)
    return max(ends, default=1.0) or 1.0


def plot_mission(result: MissionResult, structure: Structure, events: Iterable[Mapping[str, Any]],
                 path: str | Path, *, title: str | None = None) -> Path:
    """One mission: on top a Gantt chart (a row per UAV, a bar per timeline span coloured by
    state, the makespan as a vertical line), below it the wall unrolled segment after segment
    (x: metres along the wall, y: height), every brick coloured by the mission time it was
    placed and labelled with the UAV that placed it; bricks never placed are hatched grey.
    Writes ``path`` (PNG)."""
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch, Rectangle

    from skymason.planner.structure import BRICK_HEIGHT_M

    events = list(events)
    bars = timeline_bars(result.per_uav)
    n = max(len(result.per_uav), 1)
    end = _mission_end(result, events)
    placed, already = placement_times(events)

    from skymason.mission.drawing import unrolled_offsets

    offset = unrolled_offsets(structure)
    wall_len = max(max(offset[seg.id] + seg.length_m for seg in structure.segments), 1.0)
    layers = max((b.layer for b in structure.bricks), default=0) + 1
    wall_h = max((b.bottom_m + BRICK_HEIGHT_M for b in structure.bricks), default=layers * BRICK_HEIGHT_M)
    width_in = 13.0
    wall_in = min(6.0, max(1.6, (wall_h + 0.5) / (wall_len + 0.4) * width_in * 0.85))
    gantt_in = min(12.0, 0.45 * n + 1.2)
    fig = _figure(figsize=(width_in, gantt_in + wall_in + 1.4), layout="constrained")
    ax_g, ax_w = fig.subplots(2, 1, height_ratios=[gantt_in, wall_in])

    # Gantt chart
    for i, u in enumerate(result.per_uav):
        for state, spans in bars.get(u.uav, {}).items():
            ax_g.broken_barh(spans, (i - 0.38, 0.76), facecolors=STATE_COLOURS.get(state, "#000000"),
                             edgecolor="white", linewidth=0.4)
    ax_g.set_yticks(range(len(result.per_uav)), [f"UAV {u.uav}" for u in result.per_uav])
    ax_g.set_ylim(len(result.per_uav) - 0.5, -0.5)
    ax_g.set_xlim(0, end * 1.02)
    ax_g.set_xlabel("mission time, s")
    handles: list[Artist] = [Patch(facecolor=STATE_COLOURS[s], label=s) for s in STATES]
    if result.makespan_s is not None:
        ax_g.axvline(result.makespan_s, color="black", linestyle="--", linewidth=1.2)
        handles.append(Line2D([], [], color="black", linestyle="--", linewidth=1.2,
                              label=f"makespan {result.makespan_s:.1f} s"))
    else:
        t_end = max((float(e["t"]) for e in events if e.get("event") == "mission_end"), default=end)
        ax_g.axvline(t_end, color="#d62728", linestyle=":", linewidth=1.2)
        handles.append(Line2D([], [], color="#d62728", linestyle=":", linewidth=1.2,
                              label=f"mission end {t_end:.1f} s (incomplete)"))
    ax_g.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=8, frameon=False,
                title="UAV state", title_fontsize=8)
    ax_g.grid(axis="x", alpha=0.3)
    mk = "incomplete" if result.makespan_s is None else f"makespan {result.makespan_s:.1f} s"
    ax_g.set_title(f"what each UAV did ({mk}, {result.placed}/{result.bricks} bricks placed, "
                   f"{result.reallocations} re-allocations, {result.dropped_bricks} dropped)", fontsize=10)

    # the wall
    cmap = colormaps["viridis"]
    norm = Normalize(0.0, max(end, 1.0) if result.makespan_s is None else max(result.makespan_s, 1.0))
    small = len(structure.bricks) <= 300
    for b in structure.bricks:
        x0, y0 = offset[b.segment] + b.start_m, b.bottom_m
        if b.id in placed:
            t, uav = placed[b.id]
            c = cmap(norm(t))
            ax_w.add_patch(Rectangle((x0, y0), b.length_m, BRICK_HEIGHT_M, facecolor=c, edgecolor="black",
                                     linewidth=0.6))
            if small and uav is not None:
                lum = 0.299 * c[0] + 0.587 * c[1] + 0.114 * c[2]
                ax_w.text(x0 + b.length_m / 2, y0 + BRICK_HEIGHT_M / 2, str(uav), ha="center", va="center",
                          fontsize=7, color="black" if lum > 0.5 else "white")
        elif b.id in already:
            ax_w.add_patch(Rectangle((x0, y0), b.length_m, BRICK_HEIGHT_M, facecolor="#7f7f7f", edgecolor="black",
                                     linewidth=0.6))
        else:
            ax_w.add_patch(Rectangle((x0, y0), b.length_m, BRICK_HEIGHT_M, facecolor="#eeeeee", edgecolor="#888888",
                                     hatch="///", linewidth=0.6))
    for seg in structure.segments:
        ax_w.text(offset[seg.id] + seg.length_m / 2, -0.06, f"segment {seg.id}", ha="center", va="top", fontsize=7)
    xr, yr = wall_len + 0.4, wall_h + 0.35
    ax_w.update_datalim([(-0.2, -0.25), (wall_len + 0.2, wall_h + 0.1)])
    ax_w.autoscale_view()
    # true proportions unless the wall is so long that it would be a thin line: then the
    # heights are stretched (and the axis label says by how much)
    stretch = max(1.0, (0.6 * wall_in / yr) / (0.8 * width_in / xr))
    ax_w.set_aspect(stretch, adjustable="datalim")
    ax_w.set_xlabel("metres along the wall (segments unrolled)")
    ax_w.set_ylabel("height, m" + (f"\n(heights x{stretch:.1f})" if stretch > 1.2 else ""))
    missing = [Patch(facecolor="#eeeeee", edgecolor="#888888", hatch="///", label="never placed")]
    if already:
        missing.append(Patch(facecolor="#7f7f7f", edgecolor="black", label="on the wall at start"))
    ax_w.legend(handles=missing, loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=8, frameon=False)
    cb = fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=ax_w, orientation="horizontal", location="bottom",
                      fraction=0.08, aspect=50, pad=0.02)
    cb.set_label("time the brick was placed, mission s (label: the UAV that placed it)")
    ax_w.set_title(f"{structure.name}: the wall, bricks by placement time", fontsize=10)
    fig.suptitle(title or f"{result.structure}, {result.uavs} UAVs, {result.strategy} strategy, seed {result.seed}")
    return _save(fig, path)

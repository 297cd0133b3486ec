"""Pictures of a wall: its bricks in elevation with the assembly-graph edges, or coloured
by the UAV each brick is allocated to (paper Fig. 3 and Fig. 7). Uses matplotlib (Agg)."""

from __future__ import annotations

import textwrap
from collections.abc import Mapping
from pathlib import Path

from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.structure import BRICK_HEIGHT_M, BrickType, Structure

__all__ = ["draw_graph", "unrolled_offsets"]

TYPE_COLOURS = {BrickType.RED: "#d64541", BrickType.GREEN: "#3fa34d", BrickType.BLUE: "#3a6fd8", BrickType.ORANGE: "#f39c12"}
UAV_COLOURS = ["#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4", "#46f0f0", "#f032e6", "#bcf60c", "#fabebe", "#008080"]


def unrolled_offsets(structure: Structure) -> dict[int, float]:
    """Where each segment starts when the wall is drawn unrolled (metres along the drawing):
    segment after segment in id order, a segment whose bricks touch the previous one's (a row
    running round a corner) right after it, any other 0.6 m further."""
    seg_of = {b.id: b.segment for b in structure.bricks}
    joined = {frozenset((seg_of[a], seg_of[b])) for a, b in structure.contacts.beside}
    offset: dict[int, float] = {}
    x, prev = 0.0, None
    for seg in sorted(structure.segments, key=lambda g: g.id):
        if prev is not None:
            x += prev.length_m + (0.0 if frozenset((prev.id, seg.id)) in joined else 0.6)
        offset[seg.id] = x
        prev = seg
    return offset


def draw_graph(graph: AssemblyGraph, path: str | Path, *, allocation: Mapping[int, int] | None = None,
               edges: bool = True, title: str | None = None) -> Path:
    """Draw the wall unrolled segment after segment (x: metres along the wall, y: height),
    bricks coloured by type (or by UAV when ``allocation`` maps brick -> UAV), dependency
    edges as arrows from a brick to the brick it depends on. Writes a PNG to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    s = graph.structure
    offset = unrolled_offsets(s)
    x = max(offset[seg.id] + seg.length_m for seg in s.segments) + 0.6
    layers = max((b.layer for b in s.bricks), default=0) + 1
    width = min(60.0, max(6.0, x * 1.2))
    fig, ax = plt.subplots(figsize=(width, max(2.5, layers * BRICK_HEIGHT_M * 1.2 * width / max(x, 1.0) + 1.5)))
    centre = {}
    small = len(s.bricks) <= 200
    for b in s.bricks:
        x0 = offset[b.segment] + b.start_m
        y0 = b.bottom_m
        if allocation is not None:
            colour = UAV_COLOURS[(allocation[b.id] - 1) % len(UAV_COLOURS)]
        else:
            colour = TYPE_COLOURS[b.type]
        ax.add_patch(Rectangle((x0, y0), b.length_m, BRICK_HEIGHT_M, facecolor=colour, edgecolor="black", linewidth=0.6))
        centre[b.id] = (x0 + b.length_m / 2, y0 + BRICK_HEIGHT_M / 2)
        if small:
            label = str(b.id) if allocation is None else f"{b.id}\nU{allocation[b.id]}"
            ax.text(*centre[b.id], label, ha="center", va="center", fontsize=6, color="white")
    if edges and small:
        for u, v in graph.graph.edges:
            (x1, y1), (x2, y2) = centre[u], centre[v]
            ax.annotate("", xy=(x2, y2), xytext=(x1, y1),
                        arrowprops=dict(arrowstyle="->", color="#222222", lw=0.5, alpha=0.6, shrinkA=4, shrinkB=4))
    for seg in s.segments:
        ax.text(offset[seg.id] + seg.length_m / 2, -0.12, f"segment {seg.id}", ha="center", va="top", fontsize=7)
    ax.set_xlim(-0.2, x)
    ax.set_ylim(-0.3, layers * BRICK_HEIGHT_M + 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("metres along the wall (segments unrolled)")
    ax.set_ylabel("height above segment base, m")
    text = title or f"{s.name}: {len(s.bricks)} bricks, {graph.graph.number_of_edges()} dependencies"
    ax.set_title(textwrap.fill(text, max(40, int(width * 9))), fontsize=9)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=150)
    plt.close(fig)
    return out

"""Rows of touching bricks expanded into brick tuples: how the built-in walls and structure
files describe a wall (shared by :mod:`skymason.planner.library` and
:mod:`skymason.planner.structure_file`)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from skymason.planner.structure import BrickType

__all__ = ["rows_to_bricks"]


def rows_to_bricks(
    rows: Iterable[tuple[int, int, float, Sequence[BrickType]]], first_id: int = 1
) -> list[tuple[int, BrickType, int, int, float]]:
    """Expand rows ``(segment, layer, start_m, [types...])`` of touching bricks into brick tuples.

    Ids are given in order from ``first_id``.

    >>> rows_to_bricks([(1, 0, 0.0, [BrickType.RED, BrickType.GREEN])])
    [(1, <BrickType.RED: 0.3>, 1, 0, 0.0), (2, <BrickType.GREEN: 0.6>, 1, 0, 0.3)]
    """
    out = []
    bid = first_id
    for seg, layer, start, types in rows:
        x = start
        for t in types:
            out.append((bid, t, seg, layer, round(x, 6)))
            bid += 1
            x += t.length_m
    return out

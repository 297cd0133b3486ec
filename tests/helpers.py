"""Small hand-made walls for the tests."""

from __future__ import annotations

from skymason.planner.geometry import Ned
from skymason.planner.library import rows_to_bricks
from skymason.planner.structure import BrickType, Segment, Structure

G, R, B, O = BrickType.GREEN, BrickType.RED, BrickType.BLUE, BrickType.ORANGE


def wall(rows, *, length=2.4, gripper=0.3, bricks=None, extra=()) -> Structure:
    """One east-running segment of ``length`` metres with the given rows (segment 1)."""
    seg = Segment(1, Ned(0.0, 0.0, 0.0), 1.5707963267948966, length)
    b = rows_to_bricks([(1, layer, start, types) for layer, start, types in rows]) if bricks is None else bricks
    return Structure.build("test", [seg], b, stock=Ned(-8.0, length / 2, 0.0), gripper_length_m=gripper,
                           extra_dependencies=extra)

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


def mission_fleet(cfg, *, speedup: float, **mock):
    """The (unstarted) in-process mock fleet that ``cfg``'s mission over MAVLink expects:
    ``cfg.uavs`` vehicles on ``cfg``'s structure, laid out by
    :func:`~skymason.mission.mavlink_backend.mock_layout` (deconflicted, the default: the
    deconfliction plan's pick pads on the site and each UAV spawned where the plan starts it;
    ``deconflict=False``: the old line behind the stock), the mission's separation volume.
    As :func:`~skymason.mission.mavlink_backend.mock_fleet_for`, but the mock's own options
    (``fail_prob``, ``seed``, ``profile``, ports, ...) are given here, not taken from ``cfg``."""
    from skymason.mission.mavlink_backend import mock_layout
    from skymason.mission.prepared import prepare
    from skymason.mock_autopilot.fleet import MockFleet
    from skymason.planner.separation import Separation

    layout = mock_layout(cfg, prepare(cfg))
    mock.setdefault("separation", Separation(cfg.separation_m, cfg.separation_height_m))
    return MockFleet(n=cfg.uavs, site=layout.site, spawn=layout.spawn, speedup=speedup, **mock)

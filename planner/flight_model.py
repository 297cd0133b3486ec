"""How long a multicopter takes to fly a leg, and fitting that to measured flights.

A position-controlled multicopter does not fly at its cruise speed from the first instant:
it accelerates, cruises, brakes, and then settles inside the tolerance its controller (and
skymason's arrival test) asks for. :class:`FlightModel` is that, per axis group, as the
autopilots limit them (ArduPilot's ``WPNAV_SPEED``/``WPNAV_ACCEL`` and ``WPNAV_SPEED_UP``/``_DN``,
PX4's ``MPC_XY_*``/``MPC_Z_*``):

- each axis group (horizontal, vertical) is a trapezoid (:class:`AxisModel`): a leg of
  ``d`` metres at top speed ``v`` and acceleration ``a`` takes ``d / v + v / a`` if it reaches
  ``v`` (``d >= v**2 / a``), else ``2 * sqrt(d / a)``; an infinite acceleration
  (``inv_accel_s2_m = 0``) is a plain ``d / v``;
- each group then settles inside its tolerance (``settle_s`` at a point of transit,
  ``precise_settle_s`` at a grasp or release point, where the tolerances are tighter). A
  settle time may be negative: a vehicle counted arrived 0.5 m short of its target, at
  2 m/s, is there 0.25 s early;
- the two groups fly at once: a leg takes the later of their arrivals.

:func:`fit_axis` and :func:`fit_settle` fit these to measured legs by least squares (numpy):
the data of ``skymason calibrate``. Pure: no I/O, no clock. Distances metres, times seconds.

>>> h = AxisModel(speed_m_s=2.0, inv_accel_s2_m=0.5)   # 2 m/s, 2 m/s^2
>>> round(h.time_s(8.0), 3), round(h.time_s(1.0), 3)   # cruising, and a leg too short to
(5.0, 1.414)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from skymason.planner.geometry import Ned

__all__ = ["AxisModel", "FlightModel", "AxisFit", "fit_axis", "fit_settle"]


@dataclass(frozen=True, slots=True)
class AxisModel:
    """One axis group: a trapezoidal velocity profile of top speed ``speed_m_s`` and
    acceleration ``1 / inv_accel_s2_m`` m/s² (``inv_accel_s2_m = 0``: instantaneous, the old
    constant-speed model), then ``settle_s`` seconds until counted arrived at a point of
    transit, ``precise_settle_s`` at a grasp or release point (either may be negative)."""

    speed_m_s: float
    inv_accel_s2_m: float = 0.0
    settle_s: float = 0.0
    precise_settle_s: float = 0.0

    def __post_init__(self) -> None:
        if not (isinstance(self.speed_m_s, (int, float)) and math.isfinite(self.speed_m_s) and 0.01 <= self.speed_m_s <= 100):
            raise ValueError(f"speed must be 0.01..100 m/s, got {self.speed_m_s!r}")
        if not (isinstance(self.inv_accel_s2_m, (int, float)) and math.isfinite(self.inv_accel_s2_m)
                and 0 <= self.inv_accel_s2_m <= 100):
            raise ValueError(f"inverse acceleration must be 0..100 s²/m, got {self.inv_accel_s2_m!r}")
        for name in ("settle_s", "precise_settle_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and -10.0 <= v <= 60.0):
                raise ValueError(f"{name} must be -10..60 s, got {v!r}")

    @property
    def accel_m_s2(self) -> float:
        """The acceleration, m/s² (``inf`` for an instantaneous one)."""
        return math.inf if self.inv_accel_s2_m == 0 else 1.0 / self.inv_accel_s2_m

    def time_s(self, distance_m: float) -> float:
        """Seconds of motion over ``distance_m``, from rest to rest (no settling)."""
        d = abs(distance_m)
        v, k = self.speed_m_s, self.inv_accel_s2_m
        if d >= v * v * k:
            return d / v + v * k
        return 2.0 * math.sqrt(d * k)

    def arrival_s(self, distance_m: float, precise: bool = False) -> float:
        """Seconds from the command until counted arrived along this axis (motion and settling)."""
        return self.time_s(distance_m) + (self.precise_settle_s if precise else self.settle_s)


_STILL_M = 1e-3
"""An axis that moves less than this (metres) in a leg takes no part in its time."""


@dataclass(frozen=True, slots=True)
class FlightModel:
    """A leg's duration: the later of the two axis groups' arrivals (module docstring).
    Local NED metres, seconds.

    >>> m = FlightModel(AxisModel(2.0, 0.0, -0.25), AxisModel(1.0, 0.0, -0.3))
    >>> m.leg_s(4.0, 0.0), m.leg_s(4.0, 3.0), m.leg_s(0.0, 0.0)
    (1.75, 2.7, 0.0)
    """

    horizontal: AxisModel
    vertical: AxisModel

    def leg_s(self, horizontal_m: float, vertical_m: float, precise: bool = False) -> float:
        """Seconds from the command to arrival, ``horizontal_m`` and ``vertical_m`` away (never negative)."""
        t = 0.0
        if abs(horizontal_m) >= _STILL_M:
            t = self.horizontal.arrival_s(horizontal_m, precise)
        if abs(vertical_m) >= _STILL_M:
            t = max(t, self.vertical.arrival_s(vertical_m, precise))
        return max(0.0, t)

    def between_s(self, a: Ned, b: Ned, precise: bool = False) -> float:
        """:meth:`leg_s` from point ``a`` to point ``b``."""
        return self.leg_s(a.horizontal_distance_to(b), abs(a.down_m - b.down_m), precise)


@dataclass(frozen=True, slots=True)
class AxisFit:
    """An axis fitted to legs: the model (its ``settle_s`` at those legs' tolerance) and the
    residuals (measured minus modelled, seconds, one per leg)."""

    axis: AxisModel
    residuals_s: tuple[float, ...]

    @property
    def rms_s(self) -> float:
        r = np.asarray(self.residuals_s)
        return float(np.sqrt(np.mean(r * r))) if r.size else 0.0


def _axis_times(d: np.ndarray, v: float | np.ndarray, k: float | np.ndarray) -> np.ndarray:
    cruise = d >= v * v * k
    return np.where(cruise, d / v + v * k, 2.0 * np.sqrt(np.maximum(d * k, 0.0)))


def fit_axis(distances_m: Sequence[float], times_s: Sequence[float]) -> AxisFit:
    """Fit a trapezoid and a settle time to legs flown along one axis group: ``times_s[i]``
    seconds (command to arrival) for a leg of ``distances_m[i]``. Least squares: for each top
    speed and inverse acceleration of a grid that narrows in on the best, the settle time is
    the linear least-squares one (the mean excess); needs legs of at least two lengths (and
    short ones, below ``v**2 / a``, to tell the acceleration from the settle time).

    >>> d = [0.5, 1, 2, 4, 8, 12]
    >>> truth = AxisModel(3.0, 1 / 1.5)
    >>> f = fit_axis(d, [truth.time_s(x) + 0.4 for x in d])
    >>> round(f.axis.speed_m_s, 2), round(f.axis.accel_m_s2, 2), round(f.axis.settle_s, 2)
    (3.0, 1.5, 0.4)
    """
    d = np.asarray(distances_m, dtype=float)
    t = np.asarray(times_s, dtype=float)
    if d.shape != t.shape or d.size < 2 or len(set(np.round(d, 6))) < 2:
        raise ValueError("fitting an axis needs legs of at least two different lengths")
    if not (np.all(np.isfinite(d)) and np.all(np.isfinite(t)) and np.all(d > 0)):
        raise ValueError("leg lengths must be positive and times finite")

    def sse(v: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # for each (v, k) of the grids: the settle time that fits best (the mean excess) and the squared error
        m = _axis_times(d[None, None, :], v[:, None, None], k[None, :, None])
        s = np.mean(t - m, axis=2)
        r = t - m - s[:, :, None]
        return np.sum(r * r, axis=2), s

    v_lo, v_hi = 0.05, 2.0 * float(np.max(d / np.maximum(t, 1e-3))) + 1.0
    k_lo, k_hi = 0.0, 4.0  # inverse accelerations, s²/m: instantaneous .. 0.25 m/s²
    for _ in range(8):  # a grid that narrows around its best point
        vs, ks = np.linspace(v_lo, v_hi, 61), np.linspace(k_lo, k_hi, 61)
        err, settle = sse(vs, ks)
        i, j = np.unravel_index(int(np.argmin(err)), err.shape)
        v, k, s = float(vs[i]), float(ks[j]), float(settle[i, j])
        dv, dk = (v_hi - v_lo) / 60, (k_hi - k_lo) / 60
        v_lo, v_hi = max(0.01, v - 2 * dv), v + 2 * dv
        k_lo, k_hi = max(0.0, k - 2 * dk), k + 2 * dk
    # parsimony: an instantaneous acceleration unless the trapezoid fits clearly better (the
    # acceleration and the settle time trade off against each other on noisy legs)
    err0, settle0 = sse(np.linspace(0.01, v_hi + 2 * v, 4001), np.zeros(1))
    i0 = int(np.argmin(err0[:, 0]))
    best = float(np.sum((t - (_axis_times(d, v, k) + s)) ** 2))
    if math.sqrt(err0[i0, 0] / d.size) <= 1.1 * math.sqrt(best / d.size) + 0.005:
        v, k, s = float(np.linspace(0.01, v_hi + 2 * v, 4001)[i0]), 0.0, float(settle0[i0, 0])
    s = min(60.0, max(-10.0, s))
    r = t - (_axis_times(d, v, k) + s)
    return AxisFit(AxisModel(v, min(k, 100.0), s), tuple(float(x) for x in r))


def fit_settle(model_s: Sequence[float], times_s: Sequence[float]) -> tuple[float, tuple[float, ...]]:
    """The settle time (least squares: the mean excess) of legs whose modelled motion took
    ``model_s`` and that were measured ``times_s``, and the residuals.

    >>> fit_settle([1.0, 2.0], [1.6, 2.4])
    (0.5, (0.1, -0.1))
    """
    m = np.asarray(model_s, dtype=float)
    t = np.asarray(times_s, dtype=float)
    if m.shape != t.shape or m.size < 1:
        raise ValueError("fitting a settle time needs at least one leg")
    s = float(np.mean(t - m))
    return round(s, 12), tuple(round(float(x), 12) for x in (t - m - s))

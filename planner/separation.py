"""Separation between UAVs: a protected volume around each vehicle, and who entered whose.

Pure geometry, no clock of its own: vehicles (the simulated ones, the mock autopilot's)
tell a :class:`SeparationMonitor` where they move and when; it reports every *separation
loss*, two protected volumes overlapping, and keeps the minimum separation reached.

The protected volume of a UAV is a vertical cylinder centred on it, ``radius_m`` wide and
``height_m`` tall (:class:`Separation`). Two volumes overlap when the UAVs are closer than
``2 * radius_m`` horizontally and ``height_m`` vertically. The default, a 1.5 m radius and a
2 m height, fits an MBZIRC-class multicopter (1.5-2 m across) with its rotor wash: 3 m
between rotor hubs, 2 m between their heights. Positions are local NED metres, times mission
seconds.

Motion is piecewise linear: :meth:`SeparationMonitor.move` says a UAV goes from where it
is now to ``target`` in a straight line between two times (a hover is a move to where it
is). Moves arrive in time order (a simulation, or telemetry as it comes); every pair is
checked over each stretch of time once all the UAVs' motions are known for it, exactly: on
each piece of straight-line relative motion the closest approach and the entry into and exit
from an overlap are roots of a quadratic.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

from skymason.planner.geometry import Ned

__all__ = ["Separation", "SeparationLoss", "SeparationMonitor", "DEFAULT_SEPARATION", "Track", "Path", "overlaps"]


@dataclass(frozen=True, slots=True)
class Separation:
    """The protected volume: a cylinder of ``radius_m`` (metres, horizontal) and ``height_m``
    (metres, vertical extent; the UAV at its middle)."""

    radius_m: float = 1.5
    height_m: float = 2.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.radius_m) and 0.0 < self.radius_m <= 100.0):
            raise ValueError(f"separation radius must be in (0, 100] m, got {self.radius_m}")
        if not (math.isfinite(self.height_m) and 0.0 < self.height_m <= 100.0):
            raise ValueError(f"separation height must be in (0, 100] m, got {self.height_m}")

    @property
    def horizontal_m(self) -> float:
        """The horizontal distance below which two volumes overlap (if vertically close too)."""
        return 2.0 * self.radius_m

    def overlap(self, a: Ned, b: Ned) -> bool:
        return (math.hypot(a.north_m - b.north_m, a.east_m - b.east_m) < self.horizontal_m
                and abs(a.down_m - b.down_m) < self.height_m)


DEFAULT_SEPARATION = Separation()


@dataclass(frozen=True, slots=True)
class SeparationLoss:
    """UAVs ``a`` < ``b`` had overlapping volumes from ``start_s`` (``end_s`` once apart);
    ``distance_m`` is their closest horizontal distance meanwhile, ``where`` the midpoint then."""

    a: int
    b: int
    start_s: float
    end_s: float
    distance_m: float
    where: Ned


@dataclass(slots=True)
class Track:
    """Straight from ``p0`` at ``t0`` to ``p1`` at ``t1``, then at ``p1`` (until ``gone_s``)."""

    t0: float
    p0: Ned
    t1: float
    p1: Ned
    gone_s: float = math.inf  # crashed or landed: out of the air from then on

    def at(self, t: float) -> Ned:
        if t >= self.t1 or self.t1 <= self.t0:
            return self.p1
        if t <= self.t0:
            return self.p0
        f = (t - self.t0) / (self.t1 - self.t0)
        a, b = self.p0, self.p1
        return Ned(a.north_m + f * (b.north_m - a.north_m), a.east_m + f * (b.east_m - a.east_m),
                   a.down_m + f * (b.down_m - a.down_m))

    @property
    def breaks(self) -> tuple[float, ...]:
        return (self.t0, self.t1)


@dataclass(slots=True)
class Path:
    """Through ``points[i]`` at ``times[i]`` in straight lines (times increasing), then at
    the last point (until ``gone_s``): a route of several legs flown one after the other."""

    times: tuple[float, ...]
    points: tuple[Ned, ...]
    gone_s: float = math.inf

    def at(self, t: float) -> Ned:
        ts, ps = self.times, self.points
        if t <= ts[0]:
            return ps[0]
        for i in range(1, len(ts)):
            if t < ts[i]:
                f = (t - ts[i - 1]) / (ts[i] - ts[i - 1])
                a, b = ps[i - 1], ps[i]
                return Ned(a.north_m + f * (b.north_m - a.north_m), a.east_m + f * (b.east_m - a.east_m),
                           a.down_m + f * (b.down_m - a.down_m))
        return ps[-1]

    @property
    def breaks(self) -> tuple[float, ...]:
        return self.times

    @property
    def t1(self) -> float:
        return self.times[-1]


@dataclass
class SeparationMonitor:
    """Watches the UAVs' protected volumes (module docstring). ``on_loss(loss)`` is called
    when an overlap starts (``end_s`` still ``inf``); :attr:`losses` holds them all, closed
    ones with their end; :attr:`min_distance_m` is the smallest horizontal distance seen
    between two UAVs within ``height_m`` of each other (``inf`` if never)."""

    separation: Separation = DEFAULT_SEPARATION
    on_loss: Callable[[SeparationLoss], None] | None = None
    on_closer: Callable[[SeparationLoss], None] | None = None  # a loss got closer (e.g. a collision check)
    losses: list[SeparationLoss] = field(default_factory=list)
    min_distance_m: float = math.inf
    _tracks: dict[int, Track] = field(default_factory=dict)
    _checked_s: float = 0.0
    _open: dict[tuple[int, int], SeparationLoss] = field(default_factory=dict)
    _crash_s: dict[int, float] = field(default_factory=dict)
    _pair_s: dict[tuple[int, int], float] = field(default_factory=dict)  # a pair checked further than _checked_s

    @property
    def all_losses(self) -> list[SeparationLoss]:
        """Every loss seen so far, the open ones (``end_s`` still ``inf`` or still growing)
        included, by start time."""
        return sorted([*self.losses, *self._open.values()], key=lambda x: x.start_s)

    def place(self, uav: int, t: float, p: Ned) -> None:
        """UAV ``uav`` is at ``p`` from ``t`` (it appears there: a spawn or a jump)."""
        self.move(uav, t, p, t)

    def move(self, uav: int, t0: float, target: Ned, t1: float) -> None:
        """From ``t0`` UAV ``uav`` flies straight from where it is to ``target``, arriving at
        ``t1`` (and stays there until its next move). Only this UAV's pairs are checked up to
        ``t0`` now (its track is about to change); the others', when one of them moves, or
        at :meth:`check_until`: with every UAV reporting every tick, that is N pairs a report,
        not N^2."""
        tr = self._tracks.get(uav)
        if tr is None:  # it appears at t0: nothing to check with it before then
            for other in self._tracks:
                key = (uav, other) if uav < other else (other, uav)
                self._pair_s[key] = max(self._pair_s.get(key, self._checked_s), t0)
        else:
            self._check_uav_until(uav, t0)
        start = tr.at(t0) if tr is not None and t0 < tr.gone_s else target
        self._tracks[uav] = Track(t0, start, max(t1, t0), target, self._crash_s.get(uav, math.inf))

    def positions(self, t: float) -> dict[int, Ned]:
        """Where every UAV in the air is at ``t`` (as far as its last move says): what a
        site camera sees."""
        return {u: tr.at(t) for u, tr in self._tracks.items() if t < tr.gone_s}

    def remove(self, uav: int, t: float) -> None:
        """UAV ``uav`` leaves the air at ``t`` (a crash, a landing)."""
        self._check_uav_until(uav, t)
        self._out_of_the_air(uav, t)

    def remove_at(self, uav: int, t: float) -> None:
        """UAV ``uav`` will leave the air at ``t`` (a crash known in advance: a simulation)."""
        self._crash_s[uav] = min(self._crash_s.get(uav, math.inf), t)
        self._out_of_the_air(uav, t)

    def _out_of_the_air(self, uav: int, t: float) -> None:
        tr = self._tracks.get(uav)
        if tr is not None:
            tr.gone_s = min(tr.gone_s, t)

    def check_until(self, t: float) -> None:
        """Check every pair over the time not yet checked, up to ``t``: exactly, piece by
        piece of straight-line relative motion (the closest approach and the entry and exit
        of an overlap are the roots of a quadratic)."""
        base = self._checked_s
        if t <= base:
            return
        ids = sorted(u for u, tr in self._tracks.items() if base < tr.gone_s)
        for i, ua in enumerate(ids):
            for ub in ids[i + 1:]:
                lo = self._pair_s.get((ua, ub), base)
                if lo < t:
                    self._check_pair(ua, ub, lo, t)
        for key in [k for k, cur in self._open.items() if cur.end_s < t - 1e-9]:  # apart, or out of the air
            cur = self._open.pop(key)
            self.losses.append(cur)
        self._checked_s = t
        self._pair_s = {k: v for k, v in self._pair_s.items() if v > t}

    def _check_uav_until(self, uav: int, t: float) -> None:
        """Check ``uav``'s pairs up to ``t``."""
        tr = self._tracks.get(uav)
        if tr is None:
            return
        for other, tro in self._tracks.items():
            if other == uav:
                continue
            key = (uav, other) if uav < other else (other, uav)
            lo = self._pair_s.get(key, self._checked_s)
            if lo < t:
                if lo < tr.gone_s and lo < tro.gone_s:
                    self._check_pair(key[0], key[1], lo, t)
                self._pair_s[key] = t

    def _check_pair(self, ua: int, ub: int, lo: float, hi: float) -> None:
        ta, tb = self._tracks[ua], self._tracks[ub]
        if _far_apart(ta, tb, lo, hi, self.separation.height_m, max(self.separation.horizontal_m, self.min_distance_m)):
            return  # no loss possible, and no closer approach than the closest already seen
        for start, end, d, where in overlaps(ta, tb, lo, hi, self.separation, self):
            self._overlap(ua, ub, start, end, d, where)

    def _overlap(self, ua: int, ub: int, start: float, end: float, d: float, where: Ned) -> None:
        key = (ua, ub)
        cur = self._open.get(key)
        if cur is not None and start <= cur.end_s + 1e-6:  # the same loss goes on
            closer = d < cur.distance_m
            self._open[key] = now = SeparationLoss(ua, ub, cur.start_s, max(end, cur.end_s), min(d, cur.distance_m),
                                                   where if closer else cur.where)
            if closer and self.on_closer is not None:
                self.on_closer(now)
            return
        if cur is not None:
            self.losses.append(self._open.pop(key))
        loss = SeparationLoss(ua, ub, start, end, d, where)
        self._open[key] = loss
        if self.on_loss is not None:
            self.on_loss(loss)
        if self.on_closer is not None:
            self.on_closer(loss)

    def close(self, t: float) -> list[SeparationLoss]:
        """Check up to ``t`` and end the losses still open there; returns every loss."""
        self.check_until(t)
        self.losses.extend(self._open.values())
        self._open.clear()
        self.losses.sort(key=lambda x: (x.start_s, x.a, x.b))
        return self.losses


def _far_apart(ta: Track, tb: Track, lo: float, hi: float, vmax: float, hmin: float) -> bool:
    """Are the two tracks, over [lo, hi], at least ``vmax`` apart vertically or ``hmin`` apart
    horizontally, at every pair of instants? A track is one straight leg, so where it is over
    an interval is the segment between where it is at both ends: their bounding boxes tell."""
    a0, a1, b0, b1 = ta.at(lo), ta.at(hi), tb.at(lo), tb.at(hi)
    gap_d = max(min(a0.down_m, a1.down_m) - max(b0.down_m, b1.down_m),
                min(b0.down_m, b1.down_m) - max(a0.down_m, a1.down_m))
    if gap_d >= vmax:
        return True
    gap_n = max(0.0, min(a0.north_m, a1.north_m) - max(b0.north_m, b1.north_m),
                min(b0.north_m, b1.north_m) - max(a0.north_m, a1.north_m))
    gap_e = max(0.0, min(a0.east_m, a1.east_m) - max(b0.east_m, b1.east_m),
                min(b0.east_m, b1.east_m) - max(a0.east_m, a1.east_m))
    return gap_n * gap_n + gap_e * gap_e >= hmin * hmin


def overlaps(ta: Track, tb: Track, lo: float, hi: float, sep: Separation,
             seen: SeparationMonitor | None = None) -> Iterator[tuple[float, float, float, Ned]]:
    """The stretches of ``[lo, hi]`` in which two tracks' protected volumes overlap, as
    ``(start, end, closest horizontal distance, midpoint then)``; ``seen.min_distance_m``
    is lowered to the closest approach within ``height_m``."""
    hi = min(hi, ta.gone_s, tb.gone_s)
    if hi <= lo:
        return
    cuts = sorted({lo, hi} | {x for x in (*ta.breaks, *tb.breaks) if lo < x < hi})
    hmin, vmax = sep.horizontal_m, sep.height_m
    for s0, s1 in zip(cuts, cuts[1:]):
        L = s1 - s0
        pa0, pa1, pb0, pb1 = ta.at(s0), ta.at(s1), tb.at(s0), tb.at(s1)
        rn, re, rd = pa0.north_m - pb0.north_m, pa0.east_m - pb0.east_m, pa0.down_m - pb0.down_m
        vn = ((pa1.north_m - pb1.north_m) - rn) / L
        ve = ((pa1.east_m - pb1.east_m) - re) / L
        vd = ((pa1.down_m - pb1.down_m) - rd) / L
        if abs(vd) < 1e-12:  # where the two are within vmax vertically
            if abs(rd) >= vmax:
                continue
            x_lo, x_hi = 0.0, L
        else:
            r1, r2 = sorted(((-vmax - rd) / vd, (vmax - rd) / vd))
            x_lo, x_hi = max(0.0, r1), min(L, r2)
            if x_hi <= x_lo:
                continue
        aa = vn * vn + ve * ve
        bb = 2.0 * (rn * vn + re * ve)
        cc = rn * rn + re * re
        x_star = x_lo if aa < 1e-12 else min(max(-bb / (2 * aa), x_lo), x_hi)
        d_min = math.sqrt(max(0.0, aa * x_star * x_star + bb * x_star + cc))
        if seen is not None and d_min < seen.min_distance_m:
            seen.min_distance_m = d_min
        if d_min >= hmin:
            continue
        c2 = cc - hmin * hmin  # the stretch where aa x^2 + bb x + cc < hmin^2
        if aa < 1e-12:
            e_lo, e_hi = x_lo, x_hi
        else:
            disc = math.sqrt(max(0.0, bb * bb - 4 * aa * c2))
            e_lo, e_hi = max(x_lo, (-bb - disc) / (2 * aa)), min(x_hi, (-bb + disc) / (2 * aa))
        if e_hi < e_lo:
            continue
        f = x_star / L
        where = Ned(*(((a0 + f * (a1 - a0)) + (b0 + f * (b1 - b0))) / 2 for a0, a1, b0, b1 in (
            (pa0.north_m, pa1.north_m, pb0.north_m, pb1.north_m), (pa0.east_m, pa1.east_m, pb0.east_m, pb1.east_m),
            (pa0.down_m, pa1.down_m, pb0.down_m, pb1.down_m))))
        yield s0 + e_lo, s0 + e_hi, d_min, where


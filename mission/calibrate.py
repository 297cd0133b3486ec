"""``skymason calibrate``: fly a short pattern on a MAVLink vehicle and fit its durations.

The paper's planner predicts task durations online; how good those predictions are depends
on the model behind them. This command measures one vehicle (the mock autopilot, ArduCopter
SITL, a real UAV) and writes a :class:`~skymason.mission.duration_profile.DurationProfile`
that ``skymason run --profile FILE`` (every backend, the simulator included) and
``skymason experiment --profile FILE`` take: the planner's beliefs and the simulator's
durations then come from the vehicle, not from constants.

The pattern (:data:`PATTERN`), flown from where the vehicle takes off, as the mission flies
(each leg commanded as soon as the last one counts arrived, by the same tolerances):

1. take off (timed from the take-off command to the end of the climb);
2. horizontal legs of several lengths, out and back (transit tolerance): the horizontal
   trapezoid (top speed, acceleration) and settle time;
3. vertical legs of several lengths, up and back down: the vertical trapezoid;
4. the pick's and the place's descents to a precise point and climbs back (each after a
   horizontal leg and a precise goto where that leg ended, as a place settles over its slot),
   and horizontal legs to precise points: the settle times at the precise tolerances;
5. gripper grab/release round trips on the hover: the ACK latencies;
6. back over the take-off point, and land there.

Then :func:`fit` (least squares, :mod:`skymason.planner.flight_model`) and the residuals.
Times are mission seconds of the vehicle's clock (``--speedup`` as the autopilot's).
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from skymason.mission.config import ConfigError
from skymason.mission.duration_profile import DurationProfile, pick_descent_m, place_descent_m
from skymason.planner.flight_model import AxisModel, FlightModel, fit_axis, fit_settle
from skymason.planner.geometry import Ned
from skymason.vehicles.flight_profile import FlightProfile

__all__ = ["Leg", "Measurements", "Pattern", "PATTERN", "fit", "calibrate", "add_calibrate_parser", "cmd_calibrate"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Leg:
    """One measured leg: ``axis`` ``"h"`` or ``"v"``, its length, tolerance and duration."""

    axis: str
    distance_m: float
    precise: bool
    measured_s: float


@dataclass
class Measurements:
    """What the pattern measured (seconds, metres)."""

    legs: list[Leg] = field(default_factory=list)
    grab_s: list[float] = field(default_factory=list)
    release_s: list[float] = field(default_factory=list)
    hold_s: list[float] = field(default_factory=list)
    takeoff_s: float | None = None
    land_s: float | None = None


@dataclass(frozen=True)
class Pattern:
    """The legs flown (metres) and how often."""

    horizontal_m: tuple[float, ...] = (1.0, 2.0, 3.0, 5.0, 8.0, 12.0)
    vertical_m: tuple[float, ...] = (0.5, 0.9, 1.4, 2.0, 2.5)
    precise_horizontal_m: tuple[float, ...] = (1.0, 3.0)
    approach_leg_m: float = 8.0
    """The leg before each descent: a place comes from the pick pad, some metres away, and
    settles over its slot from the speed of that leg."""
    repeats: int = 2
    grip_rounds: int = 3


PATTERN = Pattern()


def fit(m: Measurements, *, pick_descent: float = 1.8, place_descent: float = 1.0,
        measured_on: dict[str, Any] | None = None) -> DurationProfile:
    """The profile that fits ``m`` best (least squares per axis group; the precise legs'
    settle times and the gripper's latencies their means), with its residuals. Pure.

    ValueError if ``m`` lacks what a fit needs (legs of two lengths per axis, a gripper round)."""
    def of(axis: str, precise: bool) -> tuple[list[float], list[float]]:
        legs = [g for g in m.legs if g.axis == axis and g.precise == precise]
        return [g.distance_m for g in legs], [g.measured_s for g in legs]

    axes: dict[str, AxisModel] = {}
    res: dict[str, Any] = {}
    for axis, name in (("h", "horizontal"), ("v", "vertical")):
        d, t = of(axis, False)
        f = fit_axis(d, t)
        a = f.axis
        pd, pt = of(axis, True)
        precise = a.settle_s
        if pd:
            precise, pr = fit_settle([a.time_s(x) for x in pd], pt)
            res[f"{name}_precise_rms_s"] = round(float(np.sqrt(np.mean(np.square(pr)))), 4)
        axes[name] = AxisModel(a.speed_m_s, a.inv_accel_s2_m, a.settle_s, max(-10.0, min(60.0, precise)))
        res[f"{name}_rms_s"] = round(f.rms_s, 4)
        res[f"{name}_max_abs_s"] = round(max(abs(r) for r in f.residuals_s), 4)
    if not m.grab_s or not m.release_s:
        raise ValueError("fitting the gripper needs a grab and a release")
    flight = FlightModel(axes["horizontal"], axes["vertical"])
    grab, release = float(np.mean(m.grab_s)), float(np.mean(m.release_s))
    hold = float(np.mean(m.hold_s)) if m.hold_s else 0.0
    res["gripper_rms_s"] = round(float(np.sqrt(np.mean(np.square(np.r_[np.subtract(m.grab_s, grab),
                                                                        np.subtract(m.release_s, release)])))), 4)
    res["legs"] = [{"axis": g.axis, "distance_m": g.distance_m, "precise": g.precise, "measured_s": round(g.measured_s, 4),
                    "model_s": round(flight.leg_s(g.distance_m if g.axis == "h" else 0.0,
                                                  g.distance_m if g.axis == "v" else 0.0, g.precise), 4)}
                   for g in m.legs]
    if m.land_s is not None:
        res["land_s"] = round(m.land_s, 3)
    return DurationProfile(flight, grab, release, m.takeoff_s, pick_descent, place_descent,
                           dict(measured_on or {}), res, hold_s=hold)


async def fly_pattern(vehicle: Any, clock: Any, pattern: Pattern = PATTERN, *, pick_descent: float = 1.8,
                      place_descent: float = 1.0, say: Callable[[str], None] = lambda s: None) -> Measurements:
    """Fly ``pattern`` on a started-or-not MAVLink vehicle (:class:`~skymason.vehicles.mavlink_actions.MavlinkActions`)
    and time it on ``clock``; the vehicle is landed at the end (also on an error)."""
    from skymason.vehicles.mavlink_actions import GRIPPER_ACTION_GRAB, GRIPPER_ACTION_RELEASE

    m = Measurements()
    take_off = vehicle._take_off
    sent: list[float] = []

    async def timed_take_off() -> None:
        sent.append(clock.now())
        await take_off()

    vehicle._take_off = timed_take_off
    say("taking off (an autopilot may refuse arming until its estimator has converged)")
    await vehicle.start()
    if sent:
        m.takeoff_s = clock.now() - sent[-1]
    try:
        base = vehicle.position
        here = base

        async def leg(axis: str, target: Ned, precise: bool = False) -> None:
            nonlocal here
            dist = here.horizontal_distance_to(target) if axis == "h" else abs(here.down_m - target.down_m)
            t0 = clock.now()
            await vehicle.fly_to(target, precise=precise)
            m.legs.append(Leg(axis, round(dist, 6), precise, clock.now() - t0))
            here = target

        def at(north_m: float, up_m: float) -> Ned:
            return Ned(base.north_m + north_m, base.east_m, base.down_m - up_m)

        # rectangles: out, up, back, down. Each leg starts as the last one is counted arrived,
        # at right angles to it (as most of a mission's legs: a reversal would start it short of
        # its start point, a continuation beyond it, by the arrival tolerance)
        say("horizontal and vertical legs")
        for _ in range(pattern.repeats):
            for i, d in enumerate(pattern.horizontal_m):
                e = pattern.vertical_m[i % len(pattern.vertical_m)]
                await leg("h", at(d, 0.0))
                await leg("v", at(d, e))
                await leg("h", at(0.0, e))
                await leg("v", at(0.0, 0.0))
        say("precise points: the pick's and the place's descents, and horizontal arrivals")
        for _ in range(pattern.repeats):
            for d in (pick_descent, place_descent):  # after a horizontal leg, as a place is (and a pick, near enough)
                if d > 0:
                    x = pattern.approach_leg_m
                    await leg("h", at(x, 0.0))
                    t0 = clock.now()  # a place settles there first (over its slot's approach point)
                    await vehicle._settle_over(at(x, 0.0))
                    m.hold_s.append(clock.now() - t0)
                    await leg("v", at(x, -d), precise=True)
                    await leg("v", at(x, 0.0))
                    await leg("h", at(0.0, 0.0))
            for d in pattern.precise_horizontal_m:
                await leg("h", at(d, 0.0), precise=True)
                await leg("h", base, precise=True)
        say("gripper round trips")
        for _ in range(pattern.grip_rounds):
            t0 = clock.now()
            await vehicle._gripper(GRIPPER_ACTION_GRAB)
            m.grab_s.append(clock.now() - t0)
            t0 = clock.now()
            await vehicle._gripper(GRIPPER_ACTION_RELEASE)
            m.release_s.append(clock.now() - t0)
    finally:
        say("landing")
        t0 = clock.now()
        try:
            await vehicle.fly_to(base)
        except Exception:  # best effort: land wherever it is
            pass
        await vehicle.land_here()
        try:
            await vehicle.wait_until(lambda: vehicle.position_known and -vehicle.position.down_m < 0.15, 90.0, "landing")
            m.land_s = clock.now() - t0
        except Exception:
            logger.warning("UAV %d did not report itself on the ground within 90 s of the land command", vehicle.uav_id)
    return m


async def calibrate(url: str, *, backend: str = "mavlink", uav: int = 1, speedup: float = 1.0,
                    profile: FlightProfile | None = None, origin: Any = None, pattern: Pattern = PATTERN,
                    signing_key: bytes | str | None = None,
                    say: Callable[[str], None] = lambda s: None) -> tuple[DurationProfile, Measurements]:
    """Connect to UAV ``uav`` behind ``url``, fly :data:`PATTERN`, land, and fit (module docstring)."""
    import datetime

    from skymason._version import __version__
    from skymason.mission.mavlink_backend import _connect
    from skymason.vehicles.clock import Clock

    clock = Clock(speedup)
    fp = profile or FlightProfile()
    closers: list[Any] = []
    try:
        urls = [url] * uav if backend == "mavsdk" else [url]  # system ids 1..uav on the one link; ours is the last
        v = (await _connect(backend, urls, uav, clock, [], signing_key, closers, fp))[uav - 1]
        if origin is not None:
            v.origin = origin
        await v.connect()
        descents = pick_descent_m(fp), place_descent_m(fp)
        m = await fly_pattern(v, clock, pattern, pick_descent=descents[0], place_descent=descents[1], say=say)
    finally:
        for close in reversed(closers):
            await close()
    where = {"url": url, "backend": backend, "system_id": uav, "autopilot": getattr(v, "flavour", None),
             "speedup": speedup, "utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
             "skymason": __version__,
             "tolerances_m": {"arrival": fp.arrival_tolerance_m, "vertical": fp.vertical_tolerance_m,
                              "precise": fp.precise_tolerance_m, "precise_vertical": fp.precise_vertical_tolerance_m}}
    if getattr(v, "vehicle_speed_m_s", None):
        where["autopilot_cruise_speed_m_s"] = v.vehicle_speed_m_s
    return fit(m, pick_descent=descents[0], place_descent=descents[1], measured_on=where), m


def format_profile(p: DurationProfile) -> str:
    """A few lines: the fitted parameters and residuals."""
    def axis(name: str, a: AxisModel) -> str:
        acc = "instantaneous" if a.inv_accel_s2_m == 0 else f"{a.accel_m_s2:.2f} m/s²"
        r = p.residuals
        return (f"  {name:<10} {a.speed_m_s:6.3f} m/s, accel {acc}, settle {a.settle_s:+.3f} s "
                f"(precise {a.precise_settle_s:+.3f} s); residuals rms {r.get(f'{name}_rms_s', math.nan):.3f} s, "
                f"max {r.get(f'{name}_max_abs_s', math.nan):.3f} s, precise rms "
                f"{r.get(f'{name}_precise_rms_s', math.nan):.3f} s")

    f = p.flight
    take = "-" if p.takeoff_s is None else f"{p.takeoff_s:.2f} s"
    return "\n".join([
        axis("horizontal", f.horizontal), axis("vertical", f.vertical),
        f"  gripper    grab {p.grab_s:.3f} s, release {p.release_s:.3f} s (rms {p.residuals.get('gripper_rms_s', 0):.3f} s); "
        f"settling over a slot {p.hold_s:.3f} s",
        f"  take-off   {take}",
        f"  pick attempt {p.pick_s:.2f} s ({p.pick_descent_m:g} m down and up), place attempt {p.place_s:.2f} s "
        f"({p.place_descent_m:g} m)",
    ])


# -- the command line --------------------------------------------------------------------------------
def add_calibrate_parser(sub: Any) -> argparse.ArgumentParser:
    """Register ``skymason calibrate`` on the subcommands ``sub``."""
    p: argparse.ArgumentParser = sub.add_parser("calibrate", help="fly a short pattern on a MAVLink vehicle and write its duration profile "
                                         "(for run/experiment --profile)")
    p.add_argument("--connect", required=True, metavar="URL",
                   help="MAVLink connection string of the vehicle: udpin:HOST:PORT, tcp:HOST:PORT, ... "
                        "(MAVSDK: udpin://HOST:PORT)")
    p.add_argument("--backend", choices=["mavlink", "mavsdk"], default="mavlink", help="(default: mavlink)")
    p.add_argument("--uav", type=int, default=1, metavar="SYSID", help="the vehicle's MAVLink system id (default: 1)")
    p.add_argument("--speedup", type=float, default=1.0, metavar="K",
                   help="mission clock speed factor, as the autopilot's simulation speed-up (default: 1)")
    p.add_argument("--origin", default=None, metavar="LAT,LON,ALT",
                   help="site origin (default: the vehicle's home; the pattern flies around its take-off point)")
    p.add_argument("--out", default="duration-profile.json", metavar="FILE",
                   help="the profile file, .json or .yaml (default: duration-profile.json)")
    p.add_argument("--repeats", type=int, default=1, metavar="N", help="times each leg is flown (default: 1)")
    p.add_argument("--json", action="store_true", help="print the profile as JSON")
    return p


def cmd_calibrate(a: argparse.Namespace, origin: Any, speedup: float) -> int:
    """``skymason calibrate`` with its parsed options ``a``, the parsed ``--origin`` and
    ``--speedup`` (the CLI's, :mod:`skymason.mission.cli`: this module imports nothing of it)."""
    import asyncio
    import json
    from dataclasses import replace

    from skymason.vehicles.base import VehicleError

    if not 1 <= a.uav <= 250:
        raise ConfigError(f"--uav: a MAVLink system id 1..250, got {a.uav}")
    if not 1 <= a.repeats <= 20:
        raise ConfigError(f"--repeats: 1..20, got {a.repeats}")
    if not a.out.strip() or "\0" in a.out:
        raise ConfigError("--out: needs a file name")
    say = (lambda s: None) if a.json else (lambda s: print(f"calibrate: {s}", file=sys.stderr))
    try:
        prof, _ = asyncio.run(calibrate(a.connect, backend=a.backend, uav=a.uav, speedup=speedup,
                                        origin=origin, pattern=replace(PATTERN, repeats=a.repeats), say=say))
    except VehicleError as exc:
        raise ConfigError(f"calibration flight failed: {exc}") from None
    out = prof.save(a.out)
    if a.json:
        print(json.dumps(prof.to_json()))
    else:
        print(f"skymason: duration profile of UAV {a.uav} at {a.connect} -> {out}")
        print(format_profile(prof))
    return 0


def legs_summary(legs: Sequence[Leg]) -> str:  # pragma: no cover - a debugging aid
    return "\n".join(f"{g.axis} {g.distance_m:5.2f} m {'P' if g.precise else ' '} {g.measured_s:6.3f} s" for g in legs)

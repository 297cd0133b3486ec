"""Predicted vs flown makespans, with and without ``skymason calibrate`` (issue 21 item 4).

For each UAV count: the simulator's makespan of the mission (``--fail-prob 0``, so that both
sides fly the same tasks) with the default duration model and with the profile that
``calibrate`` measured on the target, and the makespan flown on the target with that profile
(``run --profile``: the planner's beliefs from the vehicle). Errors are (predicted - flown) /
flown.

    .venv/bin/python bench/calibration.py --target mock --uavs 1,3 --speedup 20
    .venv/bin/python bench/calibration.py --target sitl --uavs 1 --speedup 5

The mock is the in-process mock fleet (``tests.helpers.mission_fleet``); SITL is ArduCopter
(:class:`~skymason.mission.sitl.SitlFleet`, the mission's homes): UAV 1 is calibrated, lands
where it took off, and then the whole fleet flies the mission.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from skymason.mission.calibrate import calibrate, format_profile  # noqa: E402
from skymason.mission.config import MissionConfig  # noqa: E402
from skymason.mission.duration_profile import DurationProfile, load_profile  # noqa: E402
from skymason.mission.mavlink_backend import fly  # noqa: E402
from skymason.mission.runner import simulate  # noqa: E402
from skymason.vehicles.geo import GeoOrigin  # noqa: E402

SITE_ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)


def predicted(cfg: MissionConfig, profile: DurationProfile | None) -> float:
    r = simulate(cfg if profile is None else profile.apply(cfg))
    assert r.makespan_s is not None, "the simulated mission did not complete"
    return r.makespan_s


async def on_mock(cfg: MissionConfig, speedup: float, profile_file: str | None,
                  save: str | None = None) -> tuple[DurationProfile, float]:
    from skymason.mock_autopilot.fleet import MockFleet
    from tests.helpers import mission_fleet

    if profile_file:
        prof = load_profile(profile_file)
    else:
        async with MockFleet(n=1, speedup=speedup) as one:
            prof, _ = await calibrate(one.connection_strings[0], speedup=speedup,
                                      origin=GeoOrigin(*one.configs[0].home))
        if save:
            prof.save(save)
    async with mission_fleet(cfg, speedup=speedup) as fleet:
        r = await fly(prof.apply(cfg), fleet.connection_strings, speedup=speedup,
                      origin=GeoOrigin(*fleet.configs[0].home))
    assert r.makespan_s is not None, f"the mission on the mock did not complete ({r.summary()['completion']})"
    return prof, r.makespan_s


async def on_sitl(cfg: MissionConfig, speedup: float, profile_file: str | None,
                  save: str | None = None) -> tuple[DurationProfile, float]:
    from skymason.mission.sitl import SitlFleet, mission_homes

    async with SitlFleet(mission_homes(cfg, SITE_ORIGIN), speedup=speedup) as fleet:
        if profile_file:
            prof = load_profile(profile_file)
        else:
            prof, _ = await calibrate(fleet.urls[0], speedup=speedup, origin=SITE_ORIGIN,
                                      say=lambda s: print(f"  calibrate: {s}", file=sys.stderr))
            if save:
                prof.save(save)
        r = await fly(prof.apply(cfg), fleet.urls, speedup=speedup, origin=SITE_ORIGIN)
    assert r.makespan_s is not None, f"the mission on SITL did not complete ({r.summary()['completion']})"
    return prof, r.makespan_s


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--target", choices=["mock", "sitl"], default="mock")
    ap.add_argument("--uavs", default="1,3", help="UAV counts, comma-separated (default: 1,3)")
    ap.add_argument("--speedup", type=float, default=None, help="default: 20 on the mock, 5 on SITL")
    ap.add_argument("--structure", default="icuas2020")
    ap.add_argument("--profile", default=None, metavar="FILE",
                    help="use this profile instead of calibrating (e.g. one from 'skymason calibrate')")
    ap.add_argument("--save-profile", default=None, metavar="FILE", help="write the calibrated profile here")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    speedup = a.speedup or (20.0 if a.target == "mock" else 5.0)
    rows = []
    for n in (int(x) for x in a.uavs.split(",")):
        cfg = MissionConfig(structure=a.structure, uavs=n, fail_prob=0.0)
        t0 = time.time()
        prof, flown = asyncio.run((on_mock if a.target == "mock" else on_sitl)(cfg, speedup, a.profile, a.save_profile))
        before, after = predicted(cfg, None), predicted(cfg, prof)
        row = {"target": a.target, "uavs": n, "speedup": speedup, "structure": a.structure, "flown_s": round(flown, 1),
               "predicted_default_s": round(before, 1), "error_default_pct": round(100 * (before - flown) / flown, 2),
               "predicted_calibrated_s": round(after, 1), "error_calibrated_pct": round(100 * (after - flown) / flown, 2),
               "wall_s": round(time.time() - t0, 1)}
        rows.append(row)
        if not a.json:
            print(f"{a.target}, {n} UAV{'s' if n > 1 else ''}, {a.structure}, x{speedup:g}: flown {flown:.1f} s; "
                  f"predicted {before:.1f} s default ({row['error_default_pct']:+.1f} %), "
                  f"{after:.1f} s calibrated ({row['error_calibrated_pct']:+.1f} %)   [{row['wall_s']:.0f} s wall]")
            print(format_profile(prof))
    if a.json:
        print(json.dumps(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())

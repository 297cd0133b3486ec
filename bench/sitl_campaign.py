"""Issue 21's figures: skymason on ArduCopter SITL through the site process.

Three SITL instances (real ArduPilot firmware, :class:`~skymason.mission.sitl.SitlFleet`,
homes where the mission's plan starts each UAV), the site process
(:class:`~skymason.worksite.SiteProcess`) watching every instance on its SERIAL1 and deciding
every grasp with the failure probability p, and skymason flying the mission with the default
options (deconfliction on) plus ``--grasp sensor --site`` (the site's grasp sensor and, for the
communication-less strategy, its observation of the wall). Per strategy and seed:

- *completion as the site saw it*: the site's wall holds every brick, each placed once;
- *separation losses* measured by the site from the firmware's own positions (not the mission's);
- the makespan flown against the simulator's prediction of the same mission (same structure,
  strategy, p and seed) with the duration profile ``calibrate`` measured on SITL
  (``bench/profiles/arducopter-sitl-x5.json`` unless ``--profile``), and with the defaults.
  The mission itself flies with that profile (``run --profile``: its beliefs from the vehicle).
  At p > 0 the site and the simulator draw a seed's failures differently, so one seed's two
  makespans are two draws: the summary compares the flown median with the simulator's median
  over ``--sim-seeds`` seeds.

    .venv/bin/python bench/sitl_campaign.py                      # 2 strategies x 5 seeds, p 0.25
    .venv/bin/python bench/sitl_campaign.py --seeds 1 --strategies centralized --json

Takes about 1.5 minutes of wall time per mission on two cores (speed-up 5, icuas2020).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from skymason.mission.config import MissionConfig  # noqa: E402
from skymason.mission.duration_profile import load_profile  # noqa: E402
from skymason.mission.events import EventLog  # noqa: E402
from skymason.mission.mavlink_backend import fly, mock_layout  # noqa: E402
from skymason.mission.prepared import prepare  # noqa: E402
from skymason.mission.runner import simulate  # noqa: E402
from skymason.mission.sitl import SitlFleet, free_udp_ports, mission_homes, sitl_unavailable  # noqa: E402
from skymason.planner.separation import Separation  # noqa: E402
from skymason.vehicles.clock import Clock  # noqa: E402
from skymason.vehicles.flight_profile import FlightProfile  # noqa: E402
from skymason.vehicles.geo import DEFAULT_HOME  # noqa: E402
from skymason.worksite import SiteProcess, WorkSite  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_PROFILE = ROOT / "bench" / "profiles" / "arducopter-sitl-x5.json"


def mission(a: argparse.Namespace, strategy: str, seed: int) -> MissionConfig:
    """The campaign's mission for ``strategy`` and ``seed`` (the defaults otherwise: deconflicted)."""
    return MissionConfig(structure=a.structure, uavs=a.uavs, strategy=strategy, fail_prob=a.p, seed=seed)


async def one_strategy(strategy: str, seeds: list[int], a: argparse.Namespace) -> list[dict[str, Any]]:
    prof = load_profile(a.profile)
    base = mission(a, strategy, seeds[0])
    [site_port] = free_udp_ports(1)
    rows = []
    async with SitlFleet(mission_homes(base, DEFAULT_HOME), speedup=a.speedup, serial1=[site_port] * a.uavs) as fleet:
        for seed in seeds:
            cfg = prof.apply(mission(a, strategy, seed))
            [listen] = free_udp_ports(1)
            work = WorkSite(mock_layout(cfg, prepare(cfg)).site, fail_prob=a.p, seed=seed)
            log = EventLog()
            t0 = time.time()
            async with SiteProcess(work, DEFAULT_HOME, [f"udpin:127.0.0.1:{site_port}"], f"udpout:127.0.0.1:{listen}",
                                   clock=Clock(a.speedup),
                                   separation=Separation(cfg.separation_m, cfg.separation_height_m)) as site:
                r = await fly(cfg, fleet.urls, backend="mavlink", speedup=a.speedup, origin=DEFAULT_HOME, log=log,
                              profile=FlightProfile(grasp="sensor"), site=f"udpin:127.0.0.1:{listen}")
                # the next mission starts from the ground: wait (the site watches the firmware's
                # HEARTBEATs) until every UAV has landed and disarmed after its RTL
                still = await site.wait_all_disarmed(120.0)
                if still:
                    print(f"  UAV(s) {still} still armed 120 s after the mission", file=sys.stderr)
                seen = site.summary()
            ids = [p.brick_id for p in work.site.placements]
            built = sorted(ids) == sorted(s.brick_id for s in work.site.slots) and len(ids) == len(set(ids))
            # (the simulator runs its own virtual-time loop: in a thread, beside this one)
            predicted = (await asyncio.to_thread(simulate, cfg)).makespan_s
            default = (await asyncio.to_thread(simulate, mission(a, strategy, seed))).makespan_s
            flown = r.makespan_s
            row = {"strategy": strategy, "seed": seed, "complete": bool(r.complete), "built_as_site_saw": built,
                   "site_placed": seen["placed"], "bricks": seen["bricks"], "site_dropped": seen["dropped"],
                   "separation_losses": seen.get("separation_losses"), "min_separation_m": seen.get("min_separation_m"),
                   "flown_s": None if flown is None else round(flown, 1),
                   "predicted_s": None if predicted is None else round(predicted, 1),
                   "predicted_default_s": None if default is None else round(default, 1),
                   "error_pct": None if not (flown and predicted) else round(100 * (predicted - flown) / flown, 1),
                   "error_default_pct": None if not (flown and default) else round(100 * (default - flown) / flown, 1),
                   "lost": [u.uav_id for u in r.per_uav if u.lost], "end_reason": r.end_reason,
                   "wall_s": round(time.time() - t0, 1)}
            if a.events:
                await asyncio.to_thread(write_events, log, Path(a.events) / f"{strategy}-seed{seed}.jsonl")
            rows.append(row)
            if not a.json:
                def pct(v: float | None) -> str:
                    return "-" if v is None else f"{v:+} %"

                print(f"{strategy:13s} seed {seed}: site {seen['placed']}/{seen['bricks']} "
                      f"({'built' if built else 'NOT built: ' + str(r.end_reason)}), dropped {seen['dropped']}, "
                      f"separation losses {row['separation_losses']} (closest {row['min_separation_m']} m); flown "
                      f"{row['flown_s']} s, predicted {row['predicted_s']} s ({pct(row['error_pct'])}), default model "
                      f"{row['predicted_default_s']} s ({pct(row['error_default_pct'])})  [{row['wall_s']:.0f} s wall]",
                      flush=True)
    return rows


def write_events(log: EventLog, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    log.write(path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--strategies", default="centralized,decentralized")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--p", type=float, default=0.25)
    ap.add_argument("--uavs", type=int, default=3)
    ap.add_argument("--structure", default="icuas2020")
    ap.add_argument("--speedup", type=float, default=5.0)
    ap.add_argument("--profile", default=str(DEFAULT_PROFILE))
    ap.add_argument("--sim-seeds", type=int, default=100, help="simulated seeds behind the expected makespan")
    ap.add_argument("--events", default=None, metavar="DIR", help="write each mission's event log here")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    why = sitl_unavailable()
    if why is not None:
        print(f"sitl_campaign: ArduPilot SITL unavailable: {why}", file=sys.stderr)
        return 2
    rows: list[dict[str, Any]] = []
    for strategy in a.strategies.split(","):
        rows += asyncio.run(one_strategy(strategy, list(range(a.seeds)), a))
    if a.json:
        print(json.dumps(rows))
        return 0
    for strategy in a.strategies.split(","):
        mine = [r for r in rows if r["strategy"] == strategy]
        flown = [r["flown_s"] for r in mine if r["flown_s"] is not None]
        expected = expected_makespan(a, strategy)
        med = statistics.median(flown) if flown else float("nan")
        print(f"{strategy}: built as the site saw it {sum(r['built_as_site_saw'] for r in mine)}/{len(mine)}; "
              f"separation losses {sum(r['separation_losses'] or 0 for r in mine)}; flown median {med:.1f} s over "
              f"{len(flown)} seeds, simulator median {expected:.1f} s over {a.sim_seeds} seeds with the profile "
              f"({100 * (expected - med) / med:+.1f} %)")
    return 0


def expected_makespan(a: argparse.Namespace, strategy: str) -> float:
    """The simulator's median makespan over ``a.sim_seeds`` seeds with the profile: at p > 0 a
    seed's failures are drawn by the site there and by the simulator here, differently, so one
    seed's flown and simulated makespans are two draws; their medians are what compare."""
    prof = load_profile(a.profile)
    got = [simulate(prof.apply(mission(a, strategy, s))).makespan_s for s in range(a.sim_seeds)]
    return statistics.median(m for m in got if m is not None)


if __name__ == "__main__":
    sys.exit(main())

"""``skymason site``: run a site process for a mission (:mod:`skymason.worksite.process`).

The site is laid out as the mission's: the structure's slots and stock, and (deconflicted, the
default) the pick pads of the very deconfliction plan the mission flies by, for ``--uavs`` and
``--strategy``; so give it the mission's options (``--structure``, ``--uavs``, ``--strategy``,
``--separation-m``, ...) and ``--fail-prob`` / ``--seed`` for its draws. It runs until
SIGINT/SIGTERM, then prints what it saw (one JSON object with ``--json``).

Example: two ArduCopter SITL instances whose SERIAL1 send to UDP 14600 and a mission that reads
the site on 14650::

    skymason site --uavs 2 --speedup 10 --origin 47.397742,8.545594,488 \\
        --watch udpin:127.0.0.1:14600 --serve udpout:127.0.0.1:14650
    skymason run --backend mavlink --uavs 2 --speedup 10 --origin 47.397742,8.545594,488 \\
        --connect udpin:127.0.0.1:14550 --connect udpin:127.0.0.1:14551 \\
        --grasp sensor --site udpin:127.0.0.1:14650
"""

from __future__ import annotations

import argparse
import asyncio
import json
import signal
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from skymason.mission.config import MissionConfig
    from skymason.vehicles.geo import GeoOrigin

__all__ = ["add_site_parser", "cmd_site"]


def add_site_parser(sub: argparse._SubParsersAction[Any], add_mission_options: Callable[[argparse.ArgumentParser], None]) -> None:
    """Register ``skymason site`` on the subcommands ``sub``, with the mission's options."""
    p = sub.add_parser("site", help="run a site process: it watches the vehicles' positions and gripper servos and "
                                    "decides every grasp, serving the site observation and a grasp sensor per UAV")
    add_mission_options(p)
    p.add_argument("--watch", action="append", default=[], metavar="URL", required=True,
                   help="a link the vehicles' telemetry arrives on (repeatable), e.g. udpin:127.0.0.1:PORT with "
                        "ArduCopter SITL's --serial1 udpclient:127.0.0.1:PORT or the mock's --gcs-port PORT")
    p.add_argument("--serve", required=True, metavar="URL",
                   help="where the mission reads the site, e.g. udpout:127.0.0.1:PORT for a mission run with "
                        "--site udpin:127.0.0.1:PORT")
    p.add_argument("--origin", metavar="LAT,LON,ALT", default=None,
                   help="the site origin (the mission's --origin; default: the structure file's origin)")
    p.add_argument("--speedup", type=float, default=1.0, metavar="K",
                   help="the autopilots' simulation speed (SITL --speedup, the mock's); default 1")
    p.add_argument("--gripper-output", type=int, default=8, metavar="N",
                   help="the gripper servo's output, SERVO_OUTPUT_RAW servoN_raw (ArduPilot SERVON_FUNCTION 28; default 8)")
    p.add_argument("--grip-grab", type=int, default=1900, metavar="PWM", help="GRIP_GRAB (default: 1900)")
    p.add_argument("--grip-release", type=int, default=1100, metavar="PWM", help="GRIP_RELEASE (default: 1100)")
    p.add_argument("--grip-neutral", type=int, default=1500, metavar="PWM", help="GRIP_NEUTRAL (default: 1500)")
    p.add_argument("--gripper-offset-m", type=float, default=0.0, metavar="M",
                   help="the gripper point is this far below the vehicle's position (the mission's profile's)")
    p.add_argument("--stock-radius-m", type=float, default=1.0, metavar="M",
                   help="the stock zone: gripper within M horizontally of the stock point or a pick pad (default: 1.0)")
    p.add_argument("--slot-radius-m", type=float, default=0.3, metavar="M",
                   help="a release matches a slot within M horizontally of its brick centre (default: 0.3)")
    p.add_argument("--below-slack-m", type=float, default=0.05, metavar="M",
                   help="how far below the stock point or a brick centre the gripper may be (default: 0.05; a real "
                        "vehicle's position wanders more than the mock's: raise it, or fly with a release height)")
    p.add_argument("--system-id", type=int, default=251, metavar="ID", help="the site's MAVLink system id (default: 251)")
    p.add_argument("--json", action="store_true", help="print what the site saw as one JSON object on exit")


def cmd_site(cfg: MissionConfig, a: argparse.Namespace, origin: GeoOrigin | None) -> int:
    """``skymason site`` for the mission ``cfg`` (the parsed mission options), ``a`` its
    options, ``origin`` its ``--origin``."""
    from skymason.mission.config import ConfigError
    from skymason.mission.mavlink_backend import mock_layout
    from skymason.mission.prepared import prepare
    from skymason.vehicles.clock import Clock
    from skymason.vehicles.geo import GeoOrigin  # noqa: F811  (at run time)
    from skymason.planner.separation import Separation
    from skymason.worksite.model import GripperTolerances, WorkSite
    from skymason.worksite.process import GripperServo, SiteProcess

    cfg.validate()
    prep = prepare(cfg)
    if origin is None and prep.structure.geo_origin is not None:
        origin = GeoOrigin(*prep.structure.geo_origin)
    if origin is None:
        raise ConfigError("skymason site needs the site origin: --origin LAT,LON,ALT (the mission's)")
    if not a.speedup > 0:
        raise ConfigError(f"--speedup must be positive, got {a.speedup:g}")
    tol = GripperTolerances(stock_radius_m=a.stock_radius_m, slot_radius_m=a.slot_radius_m,
                            below_slack_m=a.below_slack_m)
    work = WorkSite(mock_layout(cfg, prep).site, fail_prob=cfg.fail_prob, seed=cfg.seed, tolerances=tol)
    servo = GripperServo(a.gripper_output, a.grip_grab, a.grip_release, a.grip_neutral)
    site = SiteProcess(work, origin, a.watch, a.serve, clock=Clock(a.speedup), servo=servo, system_id=a.system_id,
                       gripper_offset_m=a.gripper_offset_m,
                       separation=Separation(cfg.separation_m, cfg.separation_height_m))

    async def main() -> dict[str, Any]:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, stop.set)
            except (NotImplementedError, RuntimeError, ValueError):
                pass
        async with site:
            print(f"site: {len(work.site)} slots, watching {', '.join(a.watch)}, serving on {a.serve} as system id "
                  f"{a.system_id}; Ctrl-C to stop", file=sys.stderr, flush=True)
            await stop.wait()
        return site.summary()

    summary = asyncio.run(main())
    if a.json:
        print(json.dumps(summary))
    else:
        closest = summary.get("min_separation_m")
        print(f"site: {summary['placed']} of {summary['bricks']} bricks placed, {summary['dropped']} dropped; "
              f"gripper events {summary['outcomes']}; separation losses {summary.get('separation_losses')} "
              f"(closest {'-' if closest is None else f'{closest:.2f} m'}, from the autopilots' own positions)")
    return 0

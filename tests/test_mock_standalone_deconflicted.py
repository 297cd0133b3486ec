"""The standalone mock autopilot (``skymason mock-autopilot``, its own process) is laid out by
the deconfliction plan of the mission that flies it, and ``skymason run --backend mavlink
--deconflict`` (another process) builds the wall on it: every grasp at the plan's pick pads
works, and the mock itself, from its vehicles' physics, counts no separation loss.

Loopback only (the vehicles on free ports, the mission connecting to them with ``udpout:``),
20x speed-up as the other MAVLink tests, every process bounded in time."""

from __future__ import annotations

import asyncio
import contextlib
import json
import re
import signal
import subprocess
import sys
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from skymason.mission.config import MissionConfig
from skymason.mission.mavlink_backend import mock_fleet_for, mock_layout
from skymason.mission.runner import MAVLINK_SLOT_S, deconfliction_plan, prepare, spawn_point, vehicle_margin_m
from skymason.mock_autopilot.cli import main as mock_main

ROOT = Path(__file__).resolve().parents[1]
SPEEDUP = 20
_NUM = r"(-?\d+\.\d+)"
_PAD = re.compile(rf"^  pick pad (\d+): NED \({_NUM}, {_NUM}, {_NUM}\)$")
_UAV = re.compile(rf"^  UAV (\d+): listens ([\d.]+):(\d+), .*spawn NED \({_NUM}, {_NUM}, {_NUM}\)$")
_ORIGIN = re.compile(r"fly with --origin (\S+) ")


@dataclass
class Banner:
    """What the mock printed at start-up."""

    origin: str = ""
    layout: str = ""
    pads: dict[int, tuple[float, float, float]] = field(default_factory=dict)
    spawns: dict[int, tuple[float, float, float]] = field(default_factory=dict)
    ports: dict[int, int] = field(default_factory=dict)

    def feed(self, line: str) -> None:
        if m := _PAD.match(line):
            self.pads[int(m[1])] = (float(m[2]), float(m[3]), float(m[4]))
        elif m := _UAV.match(line):
            k = int(m[1])
            self.ports[k] = int(m[3])
            self.spawns[k] = (float(m[4]), float(m[5]), float(m[6]))
        elif m := _ORIGIN.search(line):
            self.origin = m[1]
        elif line.startswith("  layout: "):
            self.layout = line[len("  layout: "):]


def banner_of(text: str) -> Banner:
    b = Banner()
    for line in text.splitlines():
        b.feed(line)
    return b


def the_plan(n: int, strategy: str = "centralized", **options: float):
    cfg = MissionConfig(uavs=n, strategy=strategy, deconflict=True, **options)
    return deconfliction_plan(cfg, prepare(cfg), n, vehicle_margin_m(cfg), MAVLINK_SLOT_S)


def close(a: tuple[float, ...], b: tuple[float, ...], tol: float = 1e-3) -> bool:
    return len(a) == len(b) and all(abs(x - y) <= tol for x, y in zip(a, b))


# -- the layout --------------------------------------------------------------------------

QUIET_PORTS = ["--duration", "0", "--bind-port-base", "0", "--target-port", "0", "--gcs-port", "0"]


@pytest.mark.parametrize("strategy, n, options", [
    ("centralized", 3, {}), ("centralized", 10, {}), ("decentralized", 3, {}), ("decentralized", 10, {}),
    ("centralized", 4, {"separation_m": 1.0, "separation_height_m": 1.5, "airspace_margin_m": 0.5}),
    ("decentralized", 4, {"separation_m": 2.0, "airspace_margin_m": 0.2}),
])
def test_printed_pads_and_spawns_are_the_deconfliction_plans(capsys, strategy, n, options):
    """``skymason mock-autopilot`` prints one line per pick pad and per vehicle; they are
    ``deconfliction_plan(...)``'s pads and spawns for the mission with the same strategy, UAV
    count and separation options, and the vehicles are where it says."""
    flags = [f"--{k.replace('_', '-')}={v}" for k, v in options.items()]
    assert mock_main(["--vehicles", str(n), "--strategy", strategy, *flags, *QUIET_PORTS]) == 0
    out = capsys.readouterr().out
    b = banner_of(out)
    plan = the_plan(n, strategy, **options)
    assert ("lanes" in b.layout) == (strategy == "decentralized") and "deconflicted" in b.layout, b.layout
    assert sorted(b.pads) == list(range(1, n + 1)) and sorted(b.spawns) == list(range(1, n + 1)), out
    for k in range(1, n + 1):
        assert close(b.pads[k], plan.pads[k - 1].as_tuple()), (k, b.pads[k], plan.pads[k - 1])
        assert close(b.spawns[k], plan.spawn(k).as_tuple()), (k, b.spawns[k], plan.spawn(k))
    assert "mock-autopilot: end at sim" in out and "separation losses 0" in out


def test_no_deconflict_is_the_old_layout(capsys):
    """``--no-deconflict``: a line 3 m behind the stock, 2 m apart, and no pick pads."""
    assert mock_main(["--vehicles", "3", "--no-deconflict", *QUIET_PORTS]) == 0
    b = banner_of(capsys.readouterr().out)
    cfg = MissionConfig(uavs=3)
    s = prepare(cfg).structure
    assert b.pads == {} and "not deconflicted" in b.layout
    assert all(close(b.spawns[k], spawn_point(s, k, 3).as_tuple()) for k in (1, 2, 3)), b.spawns


def test_several_mock_processes_share_one_missions_layout(capsys):
    """``--first-sysid 3 --vehicles 2 --mission-uavs 5``: system ids 3 and 4 start at the
    5-UAV plan's spawns 3 and 4."""
    assert mock_main(["--vehicles", "2", "--first-sysid", "3", "--mission-uavs", "5", *QUIET_PORTS]) == 0
    b = banner_of(capsys.readouterr().out)
    plan = the_plan(5)
    assert sorted(b.spawns) == [3, 4] and len(b.pads) == 5
    assert all(close(b.spawns[k], plan.spawn(k).as_tuple()) for k in (3, 4)), b.spawns
    assert mock_main(["--vehicles", "2", "--first-sysid", "3", "--mission-uavs", "3", *QUIET_PORTS]) == 2
    assert "--mission-uavs 3" in capsys.readouterr().err


@pytest.mark.parametrize("strategy", ["centralized", "decentralized"])
def test_the_in_process_mock_has_the_same_layout(strategy):
    """``skymason demo``'s fleet (``mock_fleet_for``) and the CLI's share ``mock_layout``:
    the plan's pads on the site, the plan's spawns, and the mission's separation volume."""
    cfg = MissionConfig(uavs=3, strategy=strategy, deconflict=True, separation_m=1.2)
    prep = prepare(cfg)
    plan = the_plan(3, strategy, separation_m=1.2)
    fleet = mock_fleet_for(cfg, prep, speedup=SPEEDUP)
    assert [tuple(p) for p in fleet.site.pads] == [p.as_tuple() for p in plan.pads]
    assert [c.spawn for c in fleet.configs] == [plan.spawn(k).as_tuple() for k in (1, 2, 3)]
    assert fleet.airspace is not None and fleet.airspace.separation.radius_m == 1.2
    assert mock_layout(cfg, prep).plan is not None and mock_layout(MissionConfig(uavs=3, deconflict=False), prep).plan is None


def test_a_fleet_not_laid_out_by_the_plan_is_warned_about(caplog):
    """A deconflicted ``fly()`` says which UAVs took off away from their plan's spawn point
    (a mock started with ``--no-deconflict``: its pads are not there either)."""
    from types import SimpleNamespace

    from skymason.mission.mavlink_backend import _check_layout
    from skymason.planner.geometry import Ned

    cfg = MissionConfig(uavs=3, deconflict=True)
    plan = the_plan(3)
    s2, s3 = plan.spawn(2), plan.spawn(3)
    vehicles = [SimpleNamespace(uav_id=1, position=plan.spawn(1).above(2.5)),
                SimpleNamespace(uav_id=2, position=Ned(s2.north_m + 3.0, s2.east_m, -2.5)),
                SimpleNamespace(uav_id=3, position=Ned(s3.north_m, s3.east_m - 1.5, -2.0))]
    with caplog.at_level("WARNING", logger="skymason.mission.mavlink_backend"):
        off = _check_layout(cfg, prepare(cfg), vehicles)  # type: ignore[arg-type]
    assert off == [2, 3]
    assert "UAV 2 took off" in caplog.text and "UAV 3 took off" in caplog.text and "UAV 1 " not in caplog.text


# -- flying it ---------------------------------------------------------------------------

@dataclass
class MockProcess:
    proc: asyncio.subprocess.Process
    banner: Banner
    lines: list[str]
    summary_path: Path

    def summary(self) -> dict[str, object]:
        return json.loads(self.summary_path.read_text())


@contextlib.asynccontextmanager
async def standalone_mock(tmp_path: Path, n: int, *args: str, speedup: float = SPEEDUP) -> AsyncIterator[MockProcess]:
    """``skymason mock-autopilot`` as a subprocess on free loopback ports; its banner read,
    its stdout drained; stopped with SIGTERM (its summary JSON written then)."""
    summary = tmp_path / "mock.json"
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "skymason.mission", "mock-autopilot", "--vehicles", str(n), "--speedup", str(speedup),
        "--bind-port-base", "0", "--target-port", "0", "--gcs-port", "0", "--summary-json", str(summary), *args,
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None
    banner, lines = Banner(), []
    drain = None
    try:
        while len(banner.ports) < n:
            line = (await asyncio.wait_for(proc.stdout.readline(), timeout=60)).decode()
            if not line:
                err = await proc.stderr.read() if proc.stderr else b""
                raise AssertionError(f"the mock exited: {''.join(lines)} {err.decode()}")
            lines.append(line)
            banner.feed(line.rstrip("\n"))

        async def keep_reading() -> None:
            assert proc.stdout is not None
            while line := await proc.stdout.readline():
                lines.append(line.decode())

        drain = asyncio.ensure_future(keep_reading())
        yield MockProcess(proc, banner, lines, summary)
    finally:
        if proc.returncode is None:
            proc.send_signal(signal.SIGTERM)
        try:
            await asyncio.wait_for(proc.wait(), timeout=30)
        except TimeoutError:
            proc.kill()
            await proc.wait()
        if drain is not None:
            await asyncio.wait_for(drain, timeout=10)


async def run_mission(mock: MockProcess, n: int, *args: str, timeout_s: float,
                      speedup: float = SPEEDUP) -> tuple[int, dict, str]:
    """``skymason run --backend mavlink`` on the mock's vehicles (``udpout:`` to each one's port)."""
    connect = [a for k in sorted(mock.banner.ports) for a in ("--connect", f"udpout:127.0.0.1:{mock.banner.ports[k]}")]
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "skymason.mission", "run", "--backend", "mavlink", "--uavs", str(n),
        "--speedup", str(speedup), "--origin", mock.banner.origin, *connect, "--json", *args,
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        out, err = await asyncio.wait_for(proc.communicate(), timeout=timeout_s)
    except TimeoutError:
        proc.kill()
        out, err = await proc.communicate()
        raise AssertionError(f"skymason run did not end within {timeout_s} s: {err.decode()[-3000:]}") from None
    assert out.strip(), err.decode()[-3000:]
    return proc.returncode or 0, json.loads(out), err.decode()


async def fly_deconflicted(tmp_path: Path, n: int, p: float, seed: int, timeout_s: float,
                           strategy: str = "centralized", speedup: float = SPEEDUP) -> None:
    common = ["--fail-prob", str(p), "--seed", str(seed), "--strategy", strategy]
    async with standalone_mock(tmp_path, n, *common, speedup=speedup) as mock:
        plan = the_plan(n, strategy)
        assert all(close(mock.banner.spawns[k], plan.spawn(k).as_tuple()) for k in range(1, n + 1)), mock.banner
        events = tmp_path / "events.jsonl"
        rc, r, err = await run_mission(mock, n, "--deconflict", *common, "--events", str(events), timeout_s=timeout_s,
                                       speedup=speedup)
    summary = mock.summary()
    out = "".join(mock.lines)
    if not (rc == 0 and r["complete"]):  # what the mission did last, and each UAV's state: enough to find a stall
        tail = events.read_text().splitlines()[-40:] if events.exists() else []
        states = [(u.get("uav"), u.get("state"), u.get("placed")) for u in r.get("per_uav", [])]
        raise AssertionError(f"{r['end_reason']}; UAVs {states}; last events:\n" + "\n".join(tail) + err[-3000:])
    assert r["placed"] == r["bricks"] == summary["bricks"] == summary["site_placed"]
    assert "took off at" not in err, err  # the mission found every UAV where its plan starts it
    assert summary["separation_watched"] is True
    assert summary["separation_losses"] == 0 and summary["losses"] == [] and summary["collisions"] == 0, summary
    assert "separation loss:" not in out and "separation losses 0" in out, out
    assert summary["min_separation_m"] is not None and summary["min_separation_m"] >= 3.0, summary
    if p == 0:  # every grasp at the plan's pads works (the bug: every one failed)
        assert all(u["pick_fails"] == 0 for u in r["per_uav"]), r["per_uav"]
        if strategy == "centralized":  # (communication-less UAVs let go off the wall bricks placed meanwhile)
            assert all(u["place_fails"] == 0 for u in r["per_uav"]), r["per_uav"]
            assert r["dropped_bricks"] == 0 and summary["site_dropped"] == 0


@pytest.mark.asyncio
@pytest.mark.timeout(300)
@pytest.mark.parametrize("p, seed", [(0.0, 0), (0.25, 1)])
async def test_standalone_mock_and_skymason_run_three_uavs(tmp_path, p, seed):
    await fly_deconflicted(tmp_path, 3, p, seed, timeout_s=240)


@pytest.mark.asyncio
@pytest.mark.timeout(300)
async def test_standalone_mock_and_skymason_run_communication_less(tmp_path):
    """``--strategy decentralized`` on both sides: the lanes' pads and spawns."""
    await fly_deconflicted(tmp_path, 3, 0.0, 0, timeout_s=240, strategy="decentralized")



@pytest.mark.asyncio
@pytest.mark.timeout(300)
@pytest.mark.parametrize("p, seed", [(0.0, 0), (0.25, 2)])
async def test_standalone_mock_and_skymason_run_ten_uavs(tmp_path, p, seed):
    """The same with 10 vehicles (~35 s of wall time each; a mission stalled by the
    deconfliction ends at its own time limit and fails here saying so). At half the speed-up:
    one mock process emulating ten vehicles at x20 on a loaded two-core machine fell behind
    its own commands (CI: no COMMAND_ACK for the take-off from any of the ten)."""
    await fly_deconflicted(tmp_path, 10, p, seed, timeout_s=280, speedup=10)

"""Pictures of a mission (Gantt chart + wall by placement time) and of experiments."""

import asyncio
import sys

import pytest

from skymason.mission.cli import main
from skymason.mission.config import CrashSpec, MissionConfig
from skymason.mission.events import EventLog
from skymason.mission.metrics import STATES
from skymason.mission.plots import placement_times, plot_mission, timeline_bars
from skymason.mission.runner import prepare, simulate

PNG = b"\x89PNG\r\n\x1a\n"


def _is_png(path, min_bytes=20_000):
    data = path.read_bytes()
    return data[:8] == PNG and len(data) >= min_bytes


def test_timeline_bars_one_group_per_uav():
    r = simulate(MissionConfig(seed=3, crashes=(CrashSpec(2, 50.0),)))
    bars = timeline_bars(r.per_uav)
    assert sorted(bars) == [1, 2, 3]
    for u in r.per_uav:
        assert set(bars[u.uav]) <= set(STATES) and bars[u.uav]
        assert all(w > 0 for spans in bars[u.uav].values() for _, w in spans)
        assert sum(len(s) for s in bars[u.uav].values()) == len(u.timeline)
        assert sum(w for s in bars[u.uav].values() for _, w in s) == pytest.approx(
            sum(sp.end_s - sp.start_s for sp in u.timeline))
    assert "lost" in bars[2] and bars[2]["lost"][0][0] >= 50.0


def test_placement_times_from_the_event_log():
    log = EventLog()
    r = simulate(MissionConfig(seed=1), log=log)
    placed, already = placement_times(log.records)
    assert len(placed) == r.bricks == 23 and not already
    assert max(t for t, _ in placed.values()) == r.makespan_s
    assert {u for _, u in placed.values()} <= {1, 2, 3}


def test_run_plot_writes_a_png(tmp_path, capsys):
    out = tmp_path / "m.png"
    assert main(["run", "--plot", str(out)]) == 0
    assert "mission picture" in capsys.readouterr().out
    assert _is_png(out)
    assert "matplotlib.pyplot" not in sys.modules or not sys.modules["matplotlib.pyplot"].get_fignums()


def test_run_plot_decentralized_and_incomplete(tmp_path, capsys):
    out = tmp_path / "d.png"
    assert main(["run", "--strategy", "decentralized", "--crash", "2@40", "--json", "--plot", str(out)]) == 0
    assert capsys.readouterr().out.strip().startswith("{")  # --json stays one JSON object on stdout
    assert _is_png(out)
    out = tmp_path / "lost.png"
    assert main(["run", "--crash", "1@30", "--crash", "2@30", "--crash", "3@30", "--plot", str(out)]) == 1
    assert _is_png(out)


def test_plot_of_a_mavlink_mission(tmp_path):
    from skymason.mission.mavlink_backend import demo

    log = EventLog()
    cfg = MissionConfig(uavs=2, seed=2)
    r, _ = asyncio.run(demo(cfg, speedup=60.0, log=log))
    assert r.complete and all(u.timeline for u in r.per_uav)
    out = plot_mission(r, prepare(cfg).structure, log.records, tmp_path / "mav.png")
    assert _is_png(out)

"""The mission journal and --resume: nothing lost when a process dies (issue 9)."""

import asyncio
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from skymason.mission.cli import main
from skymason.mission.journal import Journal
from skymason.planner.assembly_graph import AssemblyGraph
from skymason.planner.library import load_structure

ROOT = Path(__file__).resolve().parents[1]
DIE = [sys.executable, str(ROOT / "tests" / "tools" / "die_after_placements.py")]


def _placements_so_far(journal_path):
    """The placements of a journal another process is writing: none before its file and
    schema exist (the child creates them; polling can come in between)."""
    try:
        return _placements(journal_path) if journal_path.exists() else []
    except sqlite3.OperationalError:  # "no such table": created, not yet initialised
        return []


def _placements(journal_path):
    db = sqlite3.connect(journal_path)
    try:
        return [b for (b,) in db.execute("SELECT brick FROM events WHERE event = 'place_ok' ORDER BY seq")]
    finally:
        db.close()


def test_a_killed_simulated_mission_resumes_and_places_every_brick_once(tmp_path, capsys):
    j, ev = tmp_path / "m.db", tmp_path / "m.jsonl"
    args = ["run", "--journal", str(j), "--events", str(ev), "--seed", "3", "--crash", "2@60"]
    p = subprocess.run(DIE + args, env={**os.environ, "KILL_AFTER": "8"}, capture_output=True, text=True, timeout=120)
    assert p.returncode == 137, p.stderr
    before = _placements(j)
    assert len(before) == 8
    # the event log was flushed event by event: nothing lost with the process
    lines = ev.read_text().splitlines()
    assert len(lines) == len(Journal.open(j).records()) and json.loads(lines[-1])["event"] == "place_ok"

    assert main(["run", "--resume", str(j), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    order = _placements(j)
    s = load_structure("icuas2020")
    assert out["complete"] and out["placed"] == 23
    assert sorted(order) == sorted(b.id for b in s.bricks)  # each brick once, none forgotten
    assert order[:8] == before and AssemblyGraph(s).is_order_valid(order)
    # the metrics cover the whole mission: the killed part's grasps are counted
    recs = Journal.open(j).records()
    assert sum(u["picks"] for u in out["per_uav"]) == sum(r["event"] in ("pick_ok", "pick_fail") for r in recs)
    assert out["makespan_s"] == pytest.approx(next(r["t"] for r in recs if r["event"] == "done"), abs=1e-3)
    assert [r["event"] for r in recs].count("resumed") == 1
    assert ev.read_text().count('"resumed"') == 1  # the events file goes on too
    # an ended mission is not resumed again
    assert main(["run", "--resume", str(j)]) == 2
    assert "this mission has ended (complete)" in capsys.readouterr().err


def test_journal_refusals_are_one_line(tmp_path, capsys):
    j = tmp_path / "m.db"
    assert main(["run", "--journal", str(j)]) == 0
    capsys.readouterr()
    assert main(["run", "--journal", str(j)]) == 2
    assert "the journal of an ended mission is there" in capsys.readouterr().err
    junk = tmp_path / "junk.db"
    junk.write_bytes(b"not a database" * 100)
    assert main(["run", "--resume", str(junk)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a skymason journal" in err
    assert main(["run", "--resume", str(tmp_path / "none.db")]) == 2
    assert "no such journal" in capsys.readouterr().err
    assert main(["run", "--resume", str(j), "--uavs", "5"]) == 2
    assert "takes the mission's options from its journal" in capsys.readouterr().err


def test_an_assignment_is_on_disk_before_the_robot_acts_on_it(tmp_path):
    """Every event is committed when emit() returns: a reader sees it at once."""
    from skymason.mission.events import EventLog

    j = Journal.create(tmp_path / "m.db", ["run"])
    log = EventLog()
    log.listeners.append(j.record)
    log.emit(1.0, 2, "assigned", 7, risky=False)
    other = sqlite3.connect(tmp_path / "m.db")
    assert other.execute("SELECT uav, brick FROM events WHERE event = 'assigned'").fetchall() == [(2, 7)]
    other.close()
    j.close()


@pytest.mark.asyncio
async def test_sigkill_mid_mavlink_mission_then_resume_places_each_brick_once(tmp_path):
    """The real thing: `skymason run` over MAVLink against a mock fleet, SIGKILLed after 5
    placements; `skymason run --resume` finishes the wall. The mock's wall holds each brick
    once and no release fell on a filled slot."""
    from skymason.mission.config import MissionConfig
    from tests.helpers import mission_fleet

    s = load_structure("icuas2020")
    j = tmp_path / "m.db"
    # the mock laid out as `skymason run --uavs 2` flies by default (deconflicted: the plan's pads and spawns)
    async with mission_fleet(MissionConfig(uavs=2), speedup=20.0, fail_prob=0.2, seed=2) as fleet:
        o = fleet.site_origin
        args = ["run", "--backend", "mavlink", "--uavs", "2", "--speedup", "20", "--journal", str(j),
                "--origin", f"{o.lat_deg},{o.lon_deg},{o.alt_m}"]
        for url in fleet.connection_strings:
            args += ["--connect", url]
        cmd = [sys.executable, "-m", "skymason.mission", *args]
        proc = await asyncio.create_subprocess_exec(*cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            await asyncio.sleep(0.2)
            if len(_placements_so_far(j)) >= 5:
                break
        proc.send_signal(signal.SIGKILL)
        await proc.wait()
        killed = _placements(j)
        assert len(killed) >= 5 and len(fleet.site.placed_brick_ids()) < len(s.bricks)
        resume = await asyncio.create_subprocess_exec(sys.executable, "-m", "skymason.mission", "run", "--resume", str(j), "--json",
                                                      cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        out, err = await asyncio.wait_for(resume.communicate(), timeout=120)
        assert resume.returncode == 0, err.decode()[-2000:]
        r = json.loads(out)
        order = _placements(j)
        # (a brick released as the process died is journaled found_placed by the resume)
        assert r["complete"] and sorted(Journal.open(j).placements()) == sorted(b.id for b in s.bricks)
        assert order[:len(killed)] == killed and len(order) == len(set(order))
        assert fleet.site.placed_brick_ids() == {b.id for b in s.bricks} and fleet.site.dropped_bricks == 0


def test_the_journal_never_keeps_the_signing_key(tmp_path, capsys):
    """A signed mission's journal holds its command line with the key blanked; resuming asks
    for the key again."""
    from skymason.mission.cli import _redacted, _resumed_argv

    key = "correct horse battery staple"
    assert _redacted(["run", "--signing-key", key, "--uavs", "2"]) == ["run", "--signing-key", "<redacted>", "--uavs", "2"]
    assert _redacted(["run", f"--signing-key={key}"]) == ["run", "--signing-key=<redacted>"]
    j = Journal.create(tmp_path / "m.db", _redacted(["run", "--backend", "mavlink", "--signing-key", key]))
    j.record({"t": 0.0, "uav": None, "event": "mission_start", "brick": None})
    j.close()
    assert not [f for f in tmp_path.iterdir() if key.encode() in f.read_bytes()]  # (the WAL too)
    with pytest.raises(Exception, match="flown signed; give --signing-key again"):
        _resumed_argv(["run", "--resume", str(tmp_path / "m.db")])
    argv, jj = _resumed_argv(["run", "--resume", str(tmp_path / "m.db"), "--signing-key", key])
    jj.close()
    assert argv.count("--signing-key") == 1 and argv[argv.index("--signing-key") + 1] == key


def test_the_signing_key_can_come_from_the_environment(monkeypatch):
    """--signing-key is visible in the process list; $SKYMASON_SIGNING_KEY is not, and a
    journal's command line never holds it."""
    import argparse

    from skymason.mission.cli import SIGNING_KEY_ENV, _key_text

    monkeypatch.setenv(SIGNING_KEY_ENV, "from the environment")
    assert _key_text(argparse.Namespace(signing_key=None)) == "from the environment"
    assert _key_text(argparse.Namespace(signing_key="given")) == "given"
    monkeypatch.delenv(SIGNING_KEY_ENV)
    assert _key_text(argparse.Namespace(signing_key=None)) is None

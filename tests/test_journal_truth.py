"""The record is the truth (issue 20, item 4): a journal that is not one, or that contradicts
its mission, is one line; creation leaves no half-made journal; after any kill the journal
equals what the site holds; SIGINT/SIGTERM stop a simulated run cleanly."""

import asyncio
import json
import math
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from skymason.mission.cli import main
from skymason.mission.events import EventLog
from skymason.mission.journal import Journal, JournalError, placements, unresolved_releases

ROOT = Path(__file__).resolve().parents[1]
DIE = [sys.executable, str(ROOT / "tests" / "tools" / "die_after_placements.py")]
SKYMASON = [sys.executable, "-m", "skymason.mission"]
SMALL = "gen:segments=1,layers=2,length=2.4,seed=1"  # 8 bricks


def _one_line_error(capsys, code, *needles):
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("skymason: error: ") and err.count("\n") == 1, err
    assert "Traceback" not in err
    for n in needles:
        assert n in err, err
    return err


def _killed_journal(path, *args, env=None):
    """A journal of a simulated mission whose process died (the die tool, a real kill)."""
    p = subprocess.run(DIE + ["run", "--journal", str(path), *args], env={**os.environ, **(env or {"KILL_AFTER": "3"})},
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert p.returncode in (137, -9), p.stderr
    return path


def _settled(path):
    """The journal in its main file alone (its WAL checkpointed), to copy or edit."""
    db = sqlite3.connect(path)
    db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    db.close()
    for side in ("-wal", "-shm"):
        Path(f"{path}{side}").unlink(missing_ok=True)
    return path


@pytest.fixture(scope="module")
def killed(tmp_path_factory):
    """One killed icuas2020 mission (2 UAVs, 6 bricks placed), settled: copy it per test."""
    d = tmp_path_factory.mktemp("killed")
    return _settled(_killed_journal(d / "k.db", "--uavs", "2", env={"KILL_AFTER": "6"}))


def _copy(src, dst):
    shutil.copy(src, dst)
    return dst


# -- 1: files that are not a (writable) journal ----------------------------------------------------
def test_files_that_are_not_a_journal_are_one_line_and_left_as_they_were(tmp_path, capsys, killed):
    cases = {}
    cases["random.db"] = (os.urandom(8192), "not a skymason journal (not an SQLite database)")
    cases["empty.db"] = (b"", "the file is empty")
    foreign = tmp_path / "foreign.db"
    db = sqlite3.connect(foreign)
    db.execute("CREATE TABLE meta (key, value)")  # another app's meta table, even
    db.execute("INSERT INTO meta VALUES ('schema', '1')")
    db.execute("CREATE TABLE photos (id INTEGER PRIMARY KEY, path TEXT)")
    db.commit()
    db.close()
    cases["foreign.db"] = (foreign.read_bytes(), "an SQLite database of another application")
    data = killed.read_bytes()
    cases["truncated.db"] = (data[: len(data) // 2], "damaged or truncated")
    cases["header-only.db"] = (data[:100], "")
    for name, (content, needle) in cases.items():
        f = tmp_path / name
        f.write_bytes(content)
        _one_line_error(capsys, main(["run", "--resume", str(f)]), needle)
        assert f.read_bytes() == content, name  # not converted to WAL, not "repaired"
        assert not Path(f"{f}-wal").exists() or name == "truncated.db"
    # --journal never overwrites what is not a journal, nor a damaged one (and points nowhere back)
    for name, needle in (("random.db", "not a skymason journal; refusing to overwrite it"),
                         ("foreign.db", "not a skymason journal; refusing to overwrite it"),
                         ("truncated.db", "a damaged journal is there")):
        f = tmp_path / name
        before = f.read_bytes()
        err = _one_line_error(capsys, main(["run", "--journal", str(f)]), needle)
        assert f.read_bytes() == before and "--resume" not in err
    # a journal's record that is no JSON, and columns that disagree with their record
    for k, sql in enumerate(("UPDATE events SET record = '{torn' WHERE seq = 5",
                             "UPDATE events SET brick = 3 WHERE seq = (SELECT MAX(seq) FROM events WHERE event = 'place_ok')")):
        f = _copy(killed, tmp_path / f"edited{k}.db")
        db = sqlite3.connect(f)
        db.execute(sql)
        db.commit()
        db.close()
        _one_line_error(capsys, main(["run", "--resume", str(f)]), "record ", "the journal")


def _unwritable(path, mode):
    """``path`` made read-only: ``chmod mode``, and as root (whom chmod does not stop) also
    immutable (``chattr +i``; the test is skipped where that is not allowed)."""
    os.chmod(path, mode)
    if os.geteuid() == 0 and subprocess.run(["chattr", "+i", str(path)], capture_output=True).returncode != 0:
        pytest.skip("running as root without chattr +i: nothing makes a file read-only")


def _writable(path, mode):
    if os.geteuid() == 0:
        subprocess.run(["chattr", "-i", str(path)], capture_output=True)
    os.chmod(path, mode)


def test_read_only_and_immutable_journals_are_one_line(killed, tmp_path, capsys):
    ro = _copy(killed, tmp_path / "ro.db")
    rodir = tmp_path / "rodir"
    rodir.mkdir()
    _copy(killed, rodir / "k.db")
    try:
        _unwritable(ro, 0o444)
        _unwritable(rodir, 0o555)
        _one_line_error(capsys, main(["run", "--resume", str(ro)]), "the journal is read-only (or immutable)",
                        "chmod u+w")
        _one_line_error(capsys, main(["run", "--resume", str(rodir / "k.db")]), f"the directory {rodir} is read-only",
                        "SQLite writes k.db-wal")
        _one_line_error(capsys, main(["run", "--journal", str(rodir / "new.db")]), "new.db")  # (checked up front)
    finally:
        _writable(ro, 0o644)
        _writable(rodir, 0o755)
    assert ro.read_bytes() == killed.read_bytes()


def test_a_journal_in_use_by_another_process_is_not_resumed_or_overwritten(killed, tmp_path, capsys):
    f = _copy(killed, tmp_path / "m.db")
    held = Journal.open(f)  # another mission process has it (a flock of its own)
    try:
        _one_line_error(capsys, main(["run", "--resume", str(f)]), "in use by another skymason process")
    finally:
        held.close()
    assert main(["run", "--resume", str(f), "--json"]) == 0  # and once it let go, it is resumed


# -- 2: a journal that contradicts its mission -------------------------------------------------
def _forge(path, *rows, delete=None):
    db = sqlite3.connect(path)
    if delete:
        db.execute(delete)
    for t, uav, event, brick, extra in rows:
        rec = {"t": t, "uav": uav, "event": event, "brick": brick, **extra}
        db.execute("INSERT INTO events (t, uav, event, brick, record) VALUES (?, ?, ?, ?, ?)",
                   (0.0 if isinstance(t, float) and math.isnan(t) else t, uav, event, brick, json.dumps(rec)))
    db.commit()
    (seq,) = db.execute("SELECT MAX(seq) FROM events").fetchone()
    db.close()
    return seq


def test_a_journal_that_contradicts_its_structure_is_refused_naming_the_first_bad_record(killed, tmp_path, capsys):
    from skymason.planner.assembly_graph import AssemblyGraph
    from skymason.planner.library import load_structure

    g = AssemblyGraph(load_structure("icuas2020"))
    recs = Journal.open(killed).records()
    last = max(r["t"] for r in recs)
    placed = [r for r in recs if r["event"] == "place_ok"]
    first = placed[0]
    unplaced = sorted(set(g.deps) - {r["brick"] for r in placed})
    # a brick one of whose dependencies no record puts on the wall (placed or being released)
    near = {r["brick"] for r in recs if r["event"] in ("place_ok", "found_placed", "releasing")}
    early = next(b for b in unplaced if any(d not in near for d in g.deps[b]))
    assert last > 60.0
    other = 2 if first["uav"] == 1 else 1
    cases = [
        ((last + 1, 1, "place_ok", 24, {}), "no brick 24 in icuas2020 (23 bricks)"),  # "placed 24" of 23
        ((last + 1, 3, "pick_ok", unplaced[0], {}), "no UAV 3 in this mission (UAVs 1..2)"),
        ((last + 1, 0, "pick_ok", unplaced[0], {}), "no UAV 0"),
        ((last + 1, other, "place_ok", first["brick"], {}), f"brick {first['brick']} is placed again"),
        ((last + 1, 1, "place_ok", early, {}), f"brick {early} is placed before brick"),
        ((last - 50.0, 1, "pick_ok", unplaced[0], {}), "its time goes back"),
        ((float("nan"), 1, "pick_ok", unplaced[0], {}), "not a finite number"),
        ((last + 1, 1, "pick_ok", unplaced[0], {"attempt": float("inf")}), "attempt is not a finite number"),
        ((last + 1, 1, "teleported", unplaced[0], {}), "no such event"),
        ((last + 1, None, "resumed", None, {"already_placed": [99]}), "already_placed names bricks"),
    ]
    for k, (row, needle) in enumerate(cases):
        f = _copy(killed, tmp_path / f"forged{k}.db")
        seq = _forge(f, row, (last + 2, 1, "place_ok", 99, {}))  # (a later bad one is not the one named)
        err = _one_line_error(capsys, main(["run", "--resume", str(f)]), needle, f"record {seq - 1} ")
        assert "cannot be resumed" in err
    # a timeline stretch of a UAV that is not there
    f = _copy(killed, tmp_path / "forged-span.db")
    db = sqlite3.connect(f)
    db.execute("INSERT INTO spans (uav, state, start_s, end_s, brick) VALUES (7, 'flying', 1.0, 2.0, NULL)")
    db.commit()
    db.close()
    _one_line_error(capsys, main(["run", "--resume", str(f)]), "timeline stretch", "no UAV 7")
    # the journal as the mission left it is resumed (the checks refuse nothing it wrote)
    f = _copy(killed, tmp_path / "true.db")
    assert main(["run", "--resume", str(f), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["complete"] and sorted(Journal.open(f).placements()) == sorted(g.deps)


@pytest.mark.parametrize("cfg", [
    dict(strategy="centralized", fail_prob=0.3, crashes="2@80"),
    dict(strategy="decentralized", fail_prob=0.3, crashes="3@60"),
    dict(strategy="centralized", fail_prob=0.5, outages="1@30:40"),
    dict(strategy="decentralized", fail_prob=0.2, deconflict=False, link_timeout_s=None),
])
def test_the_checks_refuse_no_journal_the_runtime_writes(cfg):
    """Every prefix of real journals (faults, both strategies) passes the checks."""
    from skymason.mission.config import CrashSpec, MissionConfig, OutageSpec
    from skymason.mission.runner import prepare, simulate

    kw = dict(cfg)
    crashes = tuple(CrashSpec(int(u), float(t)) for u, t in [kw.pop("crashes").split("@")]) if "crashes" in kw else ()
    outages = ()
    if "outages" in kw:
        u, rest = kw.pop("outages").split("@")
        at, dur = rest.split(":")
        outages = (OutageSpec(int(u), float(at), float(dur)),)
    c = MissionConfig(structure="icuas2020", uavs=3, seed=11, crashes=crashes, outages=outages, **kw)
    c.validate()
    j = Journal.in_memory(["run"])
    simulate(c, journal=j)
    recs = j.records()
    assert any(r["event"] == "releasing" for r in recs)
    g = prepare(c).graph
    for cut in sorted({len(recs) - 2, len(recs) // 2, len(recs) // 3, 5}):
        k = Journal.in_memory(["run"])
        for r in recs[:cut]:
            k.record(r)
        k.resumed(g, c.uavs)  # raises JournalError if a check were wrong


# -- 3: killed while the journal is being created -------------------------------------------------
def test_no_kill_during_creation_leaves_a_journal_both_resume_and_journal_refuse(tmp_path, capsys, killed):
    j = tmp_path / "m.db"
    # killed before the new journal is linked into place: there is none yet
    p = subprocess.run(DIE + ["run", "--journal", str(j), "--structure", SMALL], env={**os.environ, "KILL_ON": "creating"},
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert p.returncode == -9, p.stderr
    assert not j.exists()
    _one_line_error(capsys, main(["run", "--resume", str(j)]), "no such journal")
    # killed once it is there, before the mission started (vehicles still setting up)
    p = subprocess.run(DIE + ["run", "--journal", str(j), "--structure", SMALL], env={**os.environ, "KILL_ON": "created"},
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert p.returncode == -9, p.stderr
    err = _one_line_error(capsys, main(["run", "--resume", str(j)]), "the mission never started",
                          f"skymason run --journal {j} --structure {SMALL}")
    assert "the journal is then overwritten" in err
    # ...and --journal takes the never-started journal over
    assert main(["run", "--journal", str(j), "--structure", SMALL, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["complete"]
    # journals left half-made by older versions (no tables, or tables and no mission) are taken over too
    for name, sql in (("tables.db", "CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)"),
                      ("nothing.db", None)):
        f = tmp_path / name
        db = sqlite3.connect(f)
        db.execute("PRAGMA journal_mode=WAL")
        if sql:
            db.execute(sql)
        db.commit()
        db.close()
        if sql:  # meta alone is not ours: refused, never overwritten
            _one_line_error(capsys, main(["run", "--journal", str(f), "--structure", SMALL]), "refusing to overwrite")
        else:
            assert main(["run", "--journal", str(f), "--structure", SMALL]) == 0
    capsys.readouterr()
    # a started mission's journal is still never overwritten, nor an ended one's
    _one_line_error(capsys, main(["run", "--journal", str(j)]), "the journal of an ended mission is there")
    started = _copy(killed, tmp_path / "started.db")
    _one_line_error(capsys, main(["run", "--journal", str(started)]), "a journal is already there",
                    f"resume it with --resume {started}")
    assert not list(tmp_path.glob(".*.creating"))


# -- 4: after any kill, the journal is what the site holds ------------------------------------------
def test_releases_journaled_ahead_and_reconciled_against_the_site():
    """A release without its outcome is unresolved until a later run reconciles it; the site
    says placed (found_placed, journaled), not placed, or nothing (uncertain: warned about)."""
    from skymason.mission.runner import reconcile_releases
    from skymason.mission.journal import Resumed
    from skymason.vehicles.clock import Clock

    recs = [{"t": 0.0, "uav": None, "event": "mission_start", "brick": None, "already_placed": [1]},
            {"t": 5.0, "uav": 1, "event": "releasing", "brick": 2},
            {"t": 6.0, "uav": 1, "event": "place_ok", "brick": 2},
            {"t": 7.0, "uav": 2, "event": "releasing", "brick": 3},
            {"t": 7.5, "uav": 2, "event": "airspace_wait", "brick": 3},
            {"t": 8.0, "uav": 1, "event": "releasing", "brick": 4},
            {"t": 8.5, "uav": 3, "event": "releasing", "brick": 5},
            {"t": 9.0, "uav": 3, "event": "lost", "brick": None}]
    assert unresolved_releases(recs) == {3: (2, 7.0), 4: (1, 8.0)}
    assert placements(recs) == {1: (None, 0.0), 2: (1, 6.0)}
    assert unresolved_releases(recs + [{"t": 10.0, "uav": None, "event": "resumed", "brick": None}]) == {}
    res = Resumed(["run"], 9.0, placements(recs), {}, 0, recs, 1, unresolved_releases(recs))

    async def go(seen):
        clock = Clock()
        clock.start(9.0)
        log = EventLog()
        return reconcile_releases(res.unresolved, seen, clock, log), log

    out, log = asyncio.run(go({1, 2, 3}))
    assert out == {"placed": [3], "not_placed": [4], "uncertain": []}
    assert [(r["uav"], r["event"], r["brick"]) for r in log] == [(2, "found_placed", 3)]
    out, log = asyncio.run(go(None))
    assert out == {"placed": [], "not_placed": [], "uncertain": [3, 4]} and not log.records


@pytest.mark.parametrize("kill", ["releasing:4", "place_ok:4:before"])
def test_a_simulated_mission_killed_mid_release_resumes_with_the_journal_true(tmp_path, capsys, kill):
    """Simulated, the wall died with the process: it is rebuilt from the journal, and an
    unresolved release is a brick not placed (fetched again), certain, not guessed."""
    j = _killed_journal(tmp_path / "m.db", "--uavs", "2", env={"KILL_ON": kill})
    before = Journal.open(j)
    pending = sorted(before.resumed().unresolved)  # (the other UAV may be releasing too)
    before.close()
    assert pending
    assert main(["run", "--resume", str(j), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["complete"] and "uncertain_bricks" not in out
    recs = Journal.open(j).records()
    resumed = next(r for r in recs if r["event"] == "resumed")
    assert resumed["releases"] == {"placed": [], "not_placed": pending, "uncertain": []}
    order = [r["brick"] for r in recs if r["event"] == "place_ok"]
    assert sorted(order) == list(range(1, 24))  # every brick placed once, the unresolved one after the resume


def _journal_at(path):
    db = sqlite3.connect(path)
    try:
        return [json.loads(r) for (r,) in db.execute("SELECT record FROM events ORDER BY seq")]
    finally:
        db.close()


@pytest.mark.asyncio
async def test_sigkills_of_a_mavlink_mission_leave_the_journal_equal_to_the_mock_wall(tmp_path):
    """`skymason run` over MAVLink on a mock fleet (loopback), SIGKILLed right after a release
    (DO_GRIPPER answered, placement not journaled), right before a place_ok is journaled, and
    right after a release is journaled ahead (gripper not yet commanded); each `--resume`
    reconciles against the site, and the journal then holds exactly the mock's wall."""
    from skymason.mission.config import MissionConfig
    from tests.helpers import mission_fleet

    j = tmp_path / "m.db"
    cfg = MissionConfig(structure=SMALL, uavs=2)
    async with mission_fleet(cfg, speedup=20.0, fail_prob=0.0, seed=4) as fleet:
        o = fleet.site_origin
        args = ["run", "--backend", "mavlink", "--structure", SMALL, "--uavs", "2", "--speedup", "20",
                "--journal", str(j), "--origin", f"{o.lat_deg},{o.lon_deg},{o.alt_m}"]
        for url in fleet.connection_strings:
            args += ["--connect", url]
        runs = [(DIE + args, "release:2"), (DIE + ["run", "--resume", str(j)], "place_ok:1:before"),
                (DIE + ["run", "--resume", str(j)], "releasing:1"), (SKYMASON + ["run", "--resume", str(j), "--json"], None)]
        wall_at_kill, gap = None, []
        for k, (cmd, kill) in enumerate(runs):
            env = {**os.environ, **({"KILL_ON": kill} if kill else {})}
            proc = await asyncio.create_subprocess_exec(*cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                                                        stderr=subprocess.PIPE)
            out, err = await asyncio.wait_for(proc.communicate(), timeout=90)
            recs = _journal_at(j)
            if wall_at_kill is not None:  # this run began by reconciling the last one's releases
                i = [n for n, r in enumerate(recs) if r["event"] == "resumed"][k - 1]
                assert set(placements(recs[:i + 1])) == wall_at_kill, (kill, err.decode()[-1500:])
                assert recs[i]["releases"]["placed"] == gap  # journaled found_placed: the released brick is there
            if kill is None:
                break
            assert proc.returncode == -9, err.decode()[-2000:]
            wall = set(fleet.site.placed_brick_ids())
            journaled, pending = set(placements(recs)), unresolved_releases(recs)
            assert journaled <= wall <= journaled | set(pending), kill
            gap = sorted(wall - journaled)
            if kill.startswith(("release", "place_ok")):
                assert gap, kill  # the kill fell in the gap the journal must close
            else:  # released ahead, not on the wall (the other UAV may be mid-release too)
                last = recs[-1]
                assert last["event"] == "releasing" and last["brick"] in pending and last["brick"] not in wall
            wall_at_kill = wall
        assert proc.returncode == 0, err.decode()[-2000:]
        r = json.loads(out)
        recs = _journal_at(j)
        order = [x["brick"] for x in recs if x["event"] == "place_ok"]
        assert r["complete"] and len(order) == len(set(order))  # placed once each
        assert set(placements(recs)) == set(fleet.site.placed_brick_ids()) == set(range(1, 9))
        assert [x["event"] for x in recs].count("resumed") == 3


@pytest.mark.asyncio
async def test_a_mavlink_mission_stopped_mid_release_journals_what_the_mock_wall_holds(tmp_path):
    """Not only kills: a SIGTERM right after a release on the vehicle ends the mission before
    its place_ok; the end settles the release against the site, as a resume does."""
    from skymason.mission.config import MissionConfig
    from tests.helpers import mission_fleet

    j = tmp_path / "m.db"
    cfg = MissionConfig(structure=SMALL, uavs=2)
    async with mission_fleet(cfg, speedup=20.0, fail_prob=0.0, seed=5) as fleet:
        o = fleet.site_origin
        cmd = DIE + ["run", "--backend", "mavlink", "--structure", SMALL, "--uavs", "2", "--speedup", "20",
                     "--journal", str(j), "--origin", f"{o.lat_deg},{o.lon_deg},{o.alt_m}", "--json"]
        for url in fleet.connection_strings:
            cmd += ["--connect", url]
        proc = await asyncio.create_subprocess_exec(*cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                                    env={**os.environ, "KILL_ON": "release:3", "KILL_SIGNAL": "TERM"})
        out, err = await asyncio.wait_for(proc.communicate(), timeout=90)
        assert proc.returncode == 1, err.decode()[-2000:]
        r = json.loads(out)
        assert r["end_reason"] == "stopped (SIGINT/SIGTERM)"
        recs = _journal_at(j)
        ended = [x for x in recs if x["event"] == "found_placed" and "the mission ended" in x.get("reason", "")]
        assert len(ended) >= 1  # the third release, cut short by the stop, journaled from the site
        assert set(placements(recs)) == set(fleet.site.placed_brick_ids())
        assert r["placed"] == len(fleet.site.placed_brick_ids())


# -- 5: SIGINT and SIGTERM on a simulated run -----------------------------------------------------
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_sigint_and_sigterm_stop_a_simulated_run_cleanly(tmp_path, sig):
    ev, j = tmp_path / "m.jsonl", tmp_path / "m.db"
    cmd = SKYMASON + ["run", "--structure", "gen:segments=3,layers=6,length=30,seed=1", "--uavs", "6",
                      "--events", str(ev), "--journal", str(j), "--json"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and proc.poll() is None:
            if ev.exists() and ev.read_text().count('"place_ok"') >= 3:
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the mission ended before it could be interrupted"
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 1, err  # as a stopped MAVLink run: incomplete
    assert "Traceback" not in err and f"skymason: {sig.name}: stopping the simulated mission" in err, err
    summary = json.loads(out)
    assert summary["end_reason"] == "stopped (SIGINT/SIGTERM)" and not summary["complete"]
    events = [json.loads(x) for x in ev.read_text().splitlines()]
    names = [e["event"] for e in events]
    assert names.count("stopped") == 1 and names[-1] == "mission_end"
    assert events[-1]["reason"] == "stopped (SIGINT/SIGTERM)"
    recs = _journal_at(j)
    assert [r["event"] for r in recs] == names  # the journal has the same record, to its end
    with pytest.raises(JournalError, match=r"this mission has ended \(stopped \(SIGINT/SIGTERM\)\)"):
        Journal.open(j).resumed()

import json
import subprocess
import sys

from skymason.mission.cli import main


def test_run_json_summary(capsys):
    assert main(["run", "--json", "--seed", "4"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert {"makespan_s", "active_ratio", "bricks", "placed", "dropped_bricks", "reallocations", "lower_bound_s"} <= set(s)
    assert s["bricks"] == s["placed"] == 23 and s["uavs"] == 3 and s["strategy"] == "centralized"
    assert s["lower_bound_s"] <= s["makespan_s"] and s["efficiency"] <= 1.0 and s["expected_lower_bound_s"] > 0


def test_preset_paper_sets_the_papers_setting_and_options_still_win(capsys):
    from skymason.mission.cli import _config, build_parser

    a = build_parser("paper").parse_args(["run", "--preset", "paper", "--fault-margin", "7"])
    cfg = _config(a)
    assert cfg.heuristic == "h3" and cfg.risky and cfg.link_timeout_s is None and cfg.fault_margin_s == 7.0
    assert _config(build_parser("paper").parse_args(["run"])).fault_margin_s == 0.0
    assert main(["run", "--preset", "paper", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["complete"]


def test_run_human_table_and_faults(capsys, tmp_path):
    ev = tmp_path / "e.jsonl"
    assert main(["run", "--crash", "2@50", "--outage", "1@20:10", "--no-risky", "--heuristic", "h1",
                 "--fail-prob", "0.1", "--events", str(ev)]) == 0
    out = capsys.readouterr().out
    assert "global execution time" in out and "average active ratio" in out and "lost" in out
    events = [json.loads(l) for l in ev.read_text().splitlines()]
    assert any(e["event"] == "lost" and e["uav"] == 2 for e in events)


def test_graph_json(capsys):
    assert main(["graph", "--structure", "mbzirc2020", "--json"]) == 0
    g = json.loads(capsys.readouterr().out)
    assert len(g["bricks"]) == 46
    b = g["bricks"][0]
    assert {"id", "type", "segment", "layer", "start_m", "end_m", "height_m"} <= set(b)
    ids = {b["id"] for b in g["bricks"]}
    assert all(i in ids and j in ids for i, j in g["edges"])


def test_graph_png(tmp_path, capsys):
    out = tmp_path / "g.png"
    assert main(["graph", "--structure", "icuas2020", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_user_errors_have_no_traceback():
    for args in (["run", "--structure", "nope"], ["run", "--crash", "9@1"], ["run", "--crash", "x"],
                 ["run", "--heuristic", "h7"], ["run", "--strategy", "decentralized", "--partition-budget", "-1"],
                 ["partition", "--budget", "nan"]):
        p = subprocess.run([sys.executable, "-m", "skymason.mission", *args], capture_output=True, text=True, timeout=60)
        assert p.returncode == 2, (args, p.stderr)
        assert p.stderr.startswith("skymason: error:") and "Traceback" not in p.stderr


def test_experiment_optimal_prints_schedule_bound_and_ratios(capsys, tmp_path):
    assert main(["experiment", "optimal", "--structure", "icuas2020", "--uavs", "2", "--time-limit", "3",
                 "--json", "--out", str(tmp_path)]) == 0
    rows = json.loads(capsys.readouterr().out)
    solver = [r for r in rows if r["strategy"] == "cp-sat"]
    assert len(solver) == 1 and solver[0]["bound_s"] <= solver[0]["best_s"]
    assert sum(len(o) for o in solver[0]["schedule"]) == 23
    sims = [r for r in rows if r["strategy"] != "cp-sat"]
    assert len(sims) == 11 and all(r["consistent"] and r["vs_bound"] >= 1.0 for r in sims)
    assert (tmp_path / "optimal.json").exists() and "best schedule found" in (tmp_path / "optimal.txt").read_text()
    assert main(["experiment", "optimal", "--time-limit", "-1"]) == 2


def test_sigterm_stops_a_mavlink_mission_cleanly(tmp_path):
    """SIGTERM during a MAVLink mission: no more work, vehicles sent home, the event log flushed
    and the summary printed, within seconds."""
    import signal
    import time

    ev = tmp_path / "ev.jsonl"
    p = subprocess.Popen([sys.executable, "-m", "skymason.mission", "demo", "--json", "--events", str(ev), "--speedup", "20"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (ev.exists() and '"assigned"' in ev.read_text()):
            time.sleep(0.2)
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 1, err  # not complete
    s = json.loads(out)
    assert s["end_reason"] == "stopped (SIGINT/SIGTERM)" and s["placed"] < s["bricks"]
    events = [json.loads(l)["event"] for l in ev.read_text().splitlines()]
    assert "stopped" in events and events[-1] == "mission_end"
    assert "SIGTERM: stopping the mission" in err

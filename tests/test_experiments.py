"""Monte Carlo experiments: one worker pool per experiment, Table I / Fig. 11 outputs."""

import csv
import json
import math

import numpy as np
import pytest

import skymason.mission.experiments as ex
from skymason.mission.cli import main
from skymason.mission.config import MissionConfig

PNG = b"\x89PNG\r\n\x1a\n"


def _is_png(path, min_bytes=20_000):
    data = path.read_bytes()
    return data[:8] == PNG and len(data) >= min_bytes


def _t_cdf(t, df):
    x = np.linspace(0.0, t, 100_001)
    c = math.exp(math.lgamma((df + 1) / 2) - math.lgamma(df / 2)) / math.sqrt(df * math.pi)
    return 0.5 + np.trapezoid(c * (1 + x * x / df) ** (-(df + 1) / 2), x)


@pytest.mark.parametrize("df", [1, 3, 5, 17, 35, 99, 150, 5000])
def test_t_quantile_table_is_students(df):
    assert _t_cdf(ex.t975(df), df) == pytest.approx(0.975, abs=1e-4)


def test_mean_ci95():
    m, lo, hi = ex.mean_ci95([1.0, 2.0, 3.0, 4.0])
    assert m == 2.5 and hi - m == pytest.approx(m - lo) and hi - m == pytest.approx(3.182 * math.sqrt(5 / 3) / 2)
    assert ex.mean_ci95([7.0]) == (7.0, None, None) and ex.mean_ci95([]) == (None, None, None)
    assert ex.mean_ci95([2.0, 2.0]) == (2.0, 2.0, 2.0)


def test_one_pool_gives_the_same_results_as_in_process():
    cfgs = [MissionConfig(seed=s, heuristic=h) for s in range(3) for h in ("h0", "h3")]
    cfgs += [MissionConfig(strategy="decentralized", threshold_s=2.0, seed=s) for s in range(3)]
    here = ex.run_many(cfgs, jobs=1)
    with ex.ExperimentPool(2) as pool:
        first = ex.run_many(cfgs[:5], pool=pool)
        rest = ex.run_many(cfgs[5:], pool=pool)  # the same workers, reused
    assert first + rest == here
    assert [r["seed"] for r in here] == [c.seed for c in cfgs]


def test_an_experiment_builds_one_pool_for_all_its_rows(monkeypatch):
    made = []
    real = ex.ProcessPoolExecutor

    def counting(*a, **kw):
        made.append(kw.get("max_workers"))
        return real(*a, **kw)

    monkeypatch.setattr(ex, "ProcessPoolExecutor", counting)
    rows = ex.table1(runs=2, jobs=2)
    assert len(rows) == 7 and made == [2]
    made.clear()
    ex.fig11(runs=2, thresholds=(1, 5), jobs=1)
    assert made == []  # jobs=1: in this process


def test_table1_writes_markdown_csv_json_and_png(tmp_path, capsys):
    out = tmp_path / "t1"
    assert main(["experiment", "table1", "--runs", "5", "--jobs", "2", "--out", str(out), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)  # --json: the rows
    assert [(r["heuristic"], r["risky"]) for r in rows] == list(ex.TABLE1_ROWS)
    assert sorted(p.name for p in out.iterdir()) == ["table1.csv", "table1.json", "table1.md", "table1.png"]
    with (out / "table1.csv").open() as f:
        lines = list(csv.DictReader(f))
    assert len(lines) == 7 and (out / "table1.csv").read_text().count("\n") == 8
    assert lines[4]["heuristic"] == "h3" and lines[4]["risky"] == "True" and lines[4]["paper_makespan_s"] == "169"
    doc = json.loads((out / "table1.json").read_text())
    assert doc["settings"] | {"config": None} == {
        "structure": "icuas2020", "uavs": 3, "runs": 5, "seeds": [0, 4], "fail_prob": 0.25, "preset": None,
        "strategy": "centralized", "ci": ex.CI_METHOD, "config": None}
    assert doc["rows"] == rows and len(doc["samples"]) == 7 and len(doc["samples"][0]["makespan_s"]) == 5
    for r in doc["rows"]:
        assert r["runs"] == 5 and r["complete"] == 5
        assert r["makespan_ci95_low_s"] <= r["makespan_mean_s"] <= r["makespan_ci95_high_s"]
        assert r["active_ratio_ci95_low"] <= r["active_ratio_mean"] <= r["active_ratio_ci95_high"]
        assert r["makespan_over_bound_median"] >= 1.0 and r["makespan_median_s"] > 0
        assert "paper_makespan_s" in r and "paper_active_ratio" in r
    assert doc["rows"][0]["paper_makespan_s"] == 267 and doc["rows"][5]["paper_makespan_s"] is None
    md = (out / "table1.md").read_text()
    assert "Student t" in md and md.count("\n| h") == 7 and "Paper time" in md
    assert _is_png(out / "table1.png")


def test_table1_elsewhere_has_no_paper_column_and_applies_the_preset(tmp_path, capsys):
    out = tmp_path / "mb"
    assert main(["experiment", "table1", "--structure", "mbzirc2020", "--runs", "2", "--preset", "paper",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "h4" in text and "paper" not in text.splitlines()[0]
    doc = json.loads((out / "table1.json").read_text())
    assert all("paper_makespan_s" not in r for r in doc["rows"])
    assert "paper" not in (out / "table1.csv").read_text().splitlines()[0]
    cfg = doc["settings"]["config"]
    assert doc["settings"]["preset"] == "paper" and cfg["fault_margin_s"] == 0.0 and cfg["link_timeout_s"] is None
    assert [r["heuristic"] for r in doc["rows"]] == ["h0", "h1", "h2", "h3", "h3", "h4", "h4"]  # rows still win
    assert _is_png(out / "table1.png")


def test_fig11_writes_png_csv_json(tmp_path, capsys):
    out = tmp_path / "f"
    assert main(["experiment", "fig11", "--runs", "3", "--thresholds", "1,5", "--out", str(out)]) == 0
    assert "threshold_s" in capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == ["fig11.csv", "fig11.json", "fig11.png"]
    assert (out / "fig11.csv").read_text().count("\n") == 3
    doc = json.loads((out / "fig11.json").read_text())
    assert [r["threshold_s"] for r in doc["rows"]] == [1.0, 5.0] and doc["settings"]["thresholds_s"] == [1.0, 5.0]
    for r in doc["rows"]:
        for m in ("makespan", "active_ratio", "reallocations", "dropped"):
            unit = "_s" if m == "makespan" else ""
            assert r[f"{m}_q1{unit}"] <= r[f"{m}_median{unit}"] <= r[f"{m}_q3{unit}"]
            assert f"{m}_mean{unit}" in r
    assert _is_png(out / "fig11.png")


def test_partitions_json_and_optional_files(tmp_path, capsys):
    assert main(["experiment", "partitions", "--runs", "2", "--json", "--out", str(tmp_path)]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["partition"] for r in rows] == ["metis", "columns", "layered", "sparse"]
    assert (tmp_path / "partitions.csv").exists() and (tmp_path / "partitions.json").exists()


@pytest.mark.parametrize("args", [["fig11", "--thresholds", "1,x"], ["fig11", "--thresholds", "-1"],
                                  ["table1", "--thresholds", "1,2"], ["table1", "--runs", "0"],
                                  ["table1", "--fail-prob", "1.5"]])
def test_experiment_user_errors(args, capsys):
    assert main(["experiment", *args]) == 2
    assert capsys.readouterr().err.startswith("skymason: error:")

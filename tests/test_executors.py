"""Experiment executors: the local process pool (default) and Dask distributed (issue 11).

The same seeds give the same results whichever executor ran them; one executor per
experiment, reused by every row; a one-line refusal when Dask is asked for but missing.
The Dask tests run on LocalClusters bound to 127.0.0.1 (2 worker processes, 1 thread each)
and skip when ``distributed`` is not installed (``pip install 'skymason[dask]'``).
"""

import json
import logging
import sys

import pytest

import skymason.mission.experiments as ex
from skymason.mission.cli import main
from skymason.mission.config import ConfigError

TINY = dict(runs=3, fail_prob=0.25)  # 7 Table I rows x 3 seeds of the paper's wall: a few seconds


def _dask():
    return pytest.importorskip("distributed", reason="Dask distributed not installed: pip install 'skymason[dask]'")


def _table1_rows(argv, capsys):
    assert main(argv) == 0
    out = capsys.readouterr().out
    return json.loads(out.splitlines()[0])


@pytest.fixture
def cluster():
    """A Dask scheduler with 2 workers on 127.0.0.1, as a user would start one."""
    distributed = _dask()
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  scheduler_port=0, dashboard_address=None,
                                  scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                                  silence_logs=logging.ERROR) as c:
        yield c


def test_dask_local_cluster_gives_the_same_results_as_the_local_pool():
    _dask()
    with ex.open_executor("local", 2) as pool:
        local = [ex.run_table1(pool=pool, **TINY), ex.run_fig11(thresholds=(1, 5), pool=pool, **TINY)]
    with ex.open_executor("dask", 2) as dask:
        assert isinstance(dask, ex.DaskExecutor) and dask.jobs == 2
        workers = dask._client.scheduler_info()["workers"]
        assert len(workers) == 2 and all(w.startswith("tcp://127.0.0.1:") for w in workers)
        assert all(w["nthreads"] == 1 for w in workers.values())
        assert dask._cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        assert dask._cluster.dashboard_link.startswith("http://127.0.0.1:")
        # the same cluster for both experiments and all their rows
        remote = [ex.run_table1(pool=dask, **TINY), ex.run_fig11(thresholds=(1, 5), pool=dask, **TINY)]
    assert [e.to_json() for e in remote] == [e.to_json() for e in local]
    assert dask._client is None and dask._cluster is None  # closed on exit


def test_cli_dask_scheduler_gives_the_same_rows_and_connects_once(cluster, capsys, tmp_path, monkeypatch):
    distributed = sys.modules["distributed"]
    clients = []
    real = distributed.Client

    def counting(*a, **kw):
        clients.append(a[0] if a else kw.get("address"))
        return real(*a, **kw)

    monkeypatch.setattr(distributed, "Client", counting)
    common = ["experiment", "table1", "--runs", "3", "--json"]
    local = _table1_rows(common + ["--jobs", "2", "--out", str(tmp_path / "local")], capsys)
    assert clients == []  # the local executor does not touch Dask
    remote = _table1_rows(common + ["--executor", "dask", "--scheduler", cluster.scheduler_address,
                                    "--out", str(tmp_path / "dask")], capsys)
    assert clients == [cluster.scheduler_address]  # one client for the 7 rows
    assert len(remote) == 7 and remote == local
    assert (tmp_path / "dask" / "table1.json").read_text() == (tmp_path / "local" / "table1.json").read_text()


def test_cli_dask_makes_one_local_cluster_per_experiment(capsys, monkeypatch):
    distributed = _dask()
    made = []
    real = distributed.LocalCluster

    def counting(*a, **kw):
        made.append(kw)
        return real(*a, **kw)

    monkeypatch.setattr(distributed, "LocalCluster", counting)
    maps = []
    real_map = ex.DaskExecutor.map
    def counting_map(self, fn, items):
        maps.append(len(items))
        return real_map(self, fn, items)

    monkeypatch.setattr(ex.DaskExecutor, "map", counting_map)
    assert main(["experiment", "partitions", "--runs", "2", "--executor", "dask", "--jobs", "2", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["partition"] for r in rows] == ["metis", "columns", "layered", "sparse"]
    assert len(made) == 1 and made[0]["n_workers"] == 2 and made[0]["threads_per_worker"] == 1
    assert made[0]["host"] == "127.0.0.1"
    assert len(maps) == 1  # every row's missions in one map over the one cluster


def test_cli_local_makes_one_process_pool_per_experiment(capsys, monkeypatch):
    made = []
    real = ex.ProcessPoolExecutor

    def counting(*a, **kw):
        made.append(kw.get("max_workers"))
        return real(*a, **kw)

    monkeypatch.setattr(ex, "ProcessPoolExecutor", counting)
    assert main(["experiment", "partitions", "--runs", "2", "--jobs", "2", "--json"]) == 0
    assert len(json.loads(capsys.readouterr().out)) == 4
    assert made == [2]  # 4 rows, one pool


def test_executor_dask_without_dask_is_refused_in_one_line(capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # `import distributed` raises ImportError
    with pytest.raises(ex.ExecutorUnavailableError) as e:
        ex.open_executor("dask", 2)
    assert isinstance(e.value, ConfigError) and str(e.value) == ex.DASK_MISSING
    assert main(["experiment", "table1", "--runs", "2", "--executor", "dask"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err == f"skymason: error: {ex.DASK_MISSING}\n"
    assert "pip install 'skymason[dask]'" in err


@pytest.mark.parametrize("argv, message", [
    (["--scheduler", "tcp://127.0.0.1:8786"], "--scheduler needs --executor dask"),
    (["--executor", "dask", "--scheduler", "tcp://127.0.0.1:8786", "--jobs", "2"], "--jobs sizes the local cluster"),
])
def test_scheduler_option_errors(argv, message, capsys):
    assert main(["experiment", "table1", "--runs", "2", *argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err


def test_optimal_takes_no_executor(capsys):
    assert main(["experiment", "optimal", "--executor", "dask"]) == 2
    assert "--executor applies to table1, fig11 and partitions" in capsys.readouterr().err


@pytest.mark.parametrize("address", ["localhost:8786", "tcp://", "tcp://host", "tcp://host:0", "tcp://host:99999",
                                     "http://host:8786", "tcp://ho st:8786"])
def test_bad_scheduler_addresses_are_refused(address):
    with pytest.raises(ConfigError, match="expected a Dask scheduler address tcp://HOST:PORT"):
        ex.check_scheduler_address(address)


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:8786", "tcp://sched.lab.example:8786", "tcp://[::1]:8786"])
def test_good_scheduler_addresses(address):
    assert ex.check_scheduler_address(address) == address


def test_unreachable_scheduler_is_a_one_line_error():
    _dask()
    with pytest.raises(ConfigError, match=r"--scheduler tcp://127\.0\.0\.1:9: cannot connect to a Dask scheduler"):
        with ex.DaskExecutor(scheduler="tcp://127.0.0.1:9", connect_timeout_s=1.0):
            pass

"""The SITL launcher's pieces that need no firmware (``mission/sitl.py``): where it finds the
binary, where it puts the homes, its parameters and its command line."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from skymason.mission.cli import main
from skymason.mission.config import MissionConfig
from skymason.mission.mavlink_backend import mock_layout
from skymason.mission.runner import prepare
from skymason.mission.sitl import BINARY_ENV, SitlError, SitlFleet, mission_homes, parse_params, sitl_binary, sitl_unavailable
from skymason.vehicles.geo import DEFAULT_HOME, global_to_ned


def test_the_binary_comes_from_the_environment_and_a_missing_one_says_where_it_looked(tmp_path, monkeypatch):
    exe = tmp_path / "arducopter"
    exe.write_text("#!/bin/sh\n")
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    monkeypatch.setenv(BINARY_ENV, str(exe))
    assert sitl_binary() == exe.resolve() and sitl_unavailable() is None
    monkeypatch.setenv(BINARY_ENV, str(tmp_path / "nowhere"))
    with pytest.raises(SitlError, match=rf"no ArduCopter SITL binary at {tmp_path / 'nowhere'}; set \${BINARY_ENV}"):
        sitl_binary()
    assert "no ArduCopter SITL binary" in (sitl_unavailable() or "")


@pytest.mark.parametrize("strategy", ["centralized", "decentralized"])
def test_homes_are_where_the_deconfliction_plan_starts_each_uav_as_the_mock_spawns(strategy):
    cfg = MissionConfig(uavs=3, structure="gen:segments=3,layers=1,length=0.6", strategy=strategy)
    spawn = mock_layout(cfg, prepare(cfg)).spawn
    for k, home in enumerate(mission_homes(cfg, DEFAULT_HOME), start=1):
        n, e, d = global_to_ned(DEFAULT_HOME, home.lat_deg, home.lon_deg, home.alt_m)
        assert (n, e, d) == pytest.approx(spawn.position(k), abs=1e-6)


def test_parameters_and_fleet_arguments_are_checked_in_one_line():
    assert parse_params(["DISARM_DELAY=10"]) == {"DISARM_DELAY": 10.0}
    with pytest.raises(SitlError, match="expected NAME=VALUE"):
        parse_params(["disarm_delay=1"])
    with pytest.raises(SitlError, match="is not a number"):
        parse_params(["DISARM_DELAY=soon"])
    with pytest.raises(SitlError, match="serial1: 1 values for 2 instances"):
        SitlFleet([DEFAULT_HOME, DEFAULT_HOME], serial1=[14600])


def test_skymason_sitl_is_a_subcommand_and_refuses_in_one_line(capsys, monkeypatch):
    monkeypatch.setenv(BINARY_ENV, os.devnull + "-missing")
    with pytest.raises(SystemExit) as e:
        main(["sitl", "--help"])
    assert e.value.code == 0 and "--serial1-port" in capsys.readouterr().out
    assert main(["sitl", "--uavs", "2", "--param", "bad"]) == 2
    assert "expected NAME=VALUE" in capsys.readouterr().err
    assert main(["sitl", "--uavs", "2", "--fail-prob", "0"]) == 2
    assert "no ArduCopter SITL binary" in capsys.readouterr().err


def test_the_repository_default_is_the_shared_folder_next_to_it(monkeypatch):
    monkeypatch.delenv(BINARY_ENV, raising=False)
    expected = (Path(__file__).resolve().parents[1] / ".." / "shared" / "ardupilot" / "bin" / "arducopter").resolve()
    if expected.is_file():
        assert sitl_binary() == expected
    else:
        with pytest.raises(SitlError, match=str(expected)):
            sitl_binary()


"""The built distribution: a wheel that holds only the ``skymason`` package (the repository's
folders mapped into it), installs into a fresh virtual environment, and runs from there.

The fresh environment gets skymason's dependencies from this test environment's
site-packages (a ``.pth`` line: no download), but not skymason itself, which comes from the
wheel only."""

from __future__ import annotations

import shutil
import site
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

import skymason

ROOT = Path(__file__).resolve().parents[1]
IGNORE = shutil.ignore_patterns(".git", ".venv", "build", "dist", "results", "runs", "__pycache__", "*.egg-info",
                                ".hypothesis", ".pytest_cache", ".mypy_cache", ".ruff_cache", "*.png")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    shutil.copytree(ROOT, src, ignore=IGNORE)  # (a copy: the build writes build/ and *.egg-info)
    out = tmp / "dist"
    p = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(src)],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    (whl,) = out.glob("skymason-*.whl")
    return whl


def test_the_wheel_holds_only_the_skymason_package(wheel: Path) -> None:
    names = zipfile.ZipFile(wheel).namelist()
    top = {n.split("/", 1)[0] for n in names}
    assert top == {"skymason", f"skymason-{skymason.__version__}.dist-info"}, sorted(top)
    for f in ("skymason/__init__.py", "skymason/py.typed", "skymason/planner/partition.py",
              "skymason/vehicles/base.py", "skymason/mission/cli.py", "skymason/mock_autopilot/vehicle.py",
              "skymason/mock_autopilot/README.md"):
        assert f in names, f
    assert not [n for n in names if n.startswith("skymason/") and "/tests/" in n]


def test_the_wheel_installs_and_runs_in_a_fresh_environment(wheel: Path, tmp_path: Path) -> None:
    env = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env)], check=True, timeout=120)
    py = env / "bin" / "python"
    # the dependencies from here (one .pth line), skymason from the wheel only
    purelib = Path(subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                  capture_output=True, text=True, check=True).stdout.strip())
    ours = [p for p in {*site.getsitepackages(), sysconfig.get_paths()["purelib"]} if Path(p).is_dir()]
    (purelib / "skymason_test_dependencies.pth").write_text("\n".join(ours) + "\n")
    p = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps", "--no-index", "-q",
                        str(wheel)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    probe = (
        "import importlib.util as u, json, skymason, skymason.planner, skymason.mission, skymason.vehicles, "
        "skymason.mock_autopilot\n"
        "print(json.dumps({'file': skymason.__file__, 'version': skymason.__version__, "
        "'bare': {n: u.find_spec(n) is not None for n in ('planner', 'mission', 'vehicles', 'mock_autopilot')}, "
        "'typed': u.find_spec('skymason').submodule_search_locations[0]}))"
    )
    p = subprocess.run([str(py), "-c", probe], capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert p.returncode == 0, p.stderr[-3000:]
    import json

    got = json.loads(p.stdout)
    assert Path(got["file"]).is_relative_to(env), got  # skymason from the wheel, not the source tree
    assert got["version"] == skymason.__version__
    assert got["bare"] == {"planner": False, "mission": False, "vehicles": False, "mock_autopilot": False}, got
    assert (Path(got["typed"]) / "py.typed").exists()
    # the console script
    p = subprocess.run([str(env / "bin" / "skymason"), "--version"], capture_output=True, text=True, cwd=tmp_path,
                       timeout=120)
    assert (p.returncode, p.stdout.strip()) == (0, f"skymason {skymason.__version__}"), p.stderr
    p = subprocess.run([str(env / "bin" / "skymason"), "run", "--json", "--uavs", "2"], capture_output=True, text=True,
                       cwd=tmp_path, timeout=300)
    assert p.returncode == 0 and json.loads(p.stdout)["complete"], p.stderr[-2000:]


def test_the_version_is_the_distributions() -> None:
    import tomllib

    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert declared == skymason.__version__
    from importlib.metadata import version

    assert version("skymason") == skymason.__version__

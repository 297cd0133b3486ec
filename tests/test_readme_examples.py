"""The README's "Use it from Python" examples, run as written (each fenced block that starts
with ``# example: ...``), so that the README and the code cannot drift apart."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def examples() -> dict[str, str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(# example: ([^\n]+)\n.*?)```", text, flags=re.S)
    return {name.strip(): code for code, name in blocks}


def test_the_readme_has_both_examples() -> None:
    assert set(examples()) == {"own vehicle", "mock fleet test"}


def test_your_own_vehicle_example(tmp_path: Path) -> None:
    script = tmp_path / "own_vehicle.py"
    script.write_text(examples()["own vehicle"])
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    complete, bricks, makespan, unit = p.stdout.split()
    assert (complete, bricks, unit) == ("True", "23", "s") and 30 < float(makespan) < 600, p.stdout


@pytest.mark.timeout(600)
def test_the_mock_fleet_pytest_example(tmp_path: Path) -> None:
    test = tmp_path / "test_example.py"
    test.write_text(examples()["mock fleet test"])
    # a pytest run of its own, outside this repository (no conftest of ours): what a user gets
    p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-o", "asyncio_mode=strict",
                        "--rootdir", str(tmp_path), str(test)], capture_output=True, text=True, cwd=tmp_path, timeout=540)
    assert p.returncode == 0, p.stdout[-4000:] + p.stderr[-2000:]
    assert "1 passed" in p.stdout

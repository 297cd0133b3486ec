"""The linter (ruff, configured in pyproject.toml) and the strict type check (mypy --strict,
run by tests/tools/typecheck.py) pass on the whole repository / the whole package."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.tools import typecheck

ROOT = Path(__file__).resolve().parents[1]


def test_ruff() -> None:
    p = subprocess.run([sys.executable, "-m", "ruff", "check", "--no-cache", str(ROOT)], capture_output=True, text=True,
                       cwd=ROOT, timeout=300)
    assert p.returncode == 0, p.stdout[-5000:] + p.stderr[-2000:]


@pytest.mark.timeout(900)
def test_mypy_strict() -> None:
    p = typecheck.run()
    assert p.returncode == 0, p.stdout[-8000:] + p.stderr[-2000:]

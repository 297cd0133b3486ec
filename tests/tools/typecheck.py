"""The strict type check of the skymason package (``mypy --strict``, configured in
``pyproject.toml``)::

    .venv/bin/python -m tests.tools.typecheck

mypy finds modules by their folders, and the repository keeps ``planner/``, ``vehicles/``,
``mission/`` and ``mock_autopilot/`` at the top (the installed package maps them into
``skymason``). So the check runs on a tree of symbolic links under ``build/typecheck`` that
has the installed package's shape: ``skymason/planner -> ../../planner`` and so on. Errors
are reported against the repository's own files.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SUBPACKAGES = ("planner", "vehicles", "mission", "mock_autopilot")


def package_tree(root: Path = ROOT) -> Path:
    """``build/typecheck/skymason``, linked to the sources; returns ``build/typecheck``."""
    top = root / "build" / "typecheck"
    pkg = top / "skymason"
    pkg.mkdir(parents=True, exist_ok=True)
    wanted = {p.name: p for p in (root / "skymason").iterdir() if p.suffix in (".py", ".typed")}
    wanted.update({name: root / name for name in SUBPACKAGES})
    for existing in pkg.iterdir():
        if existing.name not in wanted or not existing.is_symlink():
            existing.unlink()
    for name, target in wanted.items():
        link = pkg / name
        if not link.is_symlink():
            link.symlink_to(os.path.relpath(target, pkg))
    return top


def run(extra: list[str] | None = None) -> subprocess.CompletedProcess[str]:
    top = package_tree()
    cmd = [sys.executable, "-m", "mypy", "--config-file", str(ROOT / "pyproject.toml"),
           "--cache-dir", str(ROOT / "build" / "mypy_cache"), "-p", "skymason", *(extra or [])]
    p = subprocess.run(cmd, cwd=top, capture_output=True, text=True)
    # report the repository's paths (skymason/planner/x.py -> planner/x.py)
    out = p.stdout
    for name in SUBPACKAGES:
        out = out.replace(f"skymason/{name}/", f"{name}/")
    return subprocess.CompletedProcess(p.args, p.returncode, out, p.stderr)


def main() -> int:
    p = run(sys.argv[1:])
    sys.stdout.write(p.stdout)
    sys.stderr.write(p.stderr)
    return p.returncode


if __name__ == "__main__":
    sys.exit(main())

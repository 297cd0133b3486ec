"""The strict type check of the skymason package (``mypy --strict``, configured in
``pyproject.toml``)::

    .venv/bin/python -m tests.tools.typecheck

mypy finds modules by their folders, and the repository keeps ``planner/``, ``vehicles/``,
``mission/`` and ``mock_autopilot/`` at the top (the installed package maps them into
``skymason``). So the check runs on a tree of symbolic links under ``build/typecheck`` that
has the installed package's shape: ``skymason/planner -> ../../planner`` and so on. Errors
are reported against the repository's own files.

pymavlink ships no type information. Its MAVLink dialect is generated Python, so stubs
generated from it by mypy's ``stubgen`` (into ``build/typecheck/stubs``, again whenever the
installed pymavlink changes) give its constants their real type (``int``) and its message
classes their names, instead of ``Any`` everywhere.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SUBPACKAGES = ("planner", "vehicles", "mission", "mock_autopilot", "worksite")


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


STUBBED = ("pymavlink.dialects.v20.common",)


def pymavlink_stubs(top: Path) -> Path:
    """Stubs of the pymavlink modules we import, generated for the installed version."""
    from importlib.metadata import version

    out = top / "stubs"
    stamp = out / f".pymavlink-{version('pymavlink')}"
    if not stamp.exists():
        code = "import sys; from mypy.stubgen import main; sys.exit(main())"  # (compiled mypy: no -m mypy.stubgen)
        subprocess.run([sys.executable, "-c", code, *(a for m in STUBBED for a in ("-m", m)), "-o", str(out)],
                       check=True, capture_output=True, text=True)
        for m in STUBBED:  # the packages above each stubbed module, so that `from a.b import c` resolves
            parts = m.split(".")
            for i in range(1, len(parts)):
                init = out.joinpath(*parts[:i], "__init__.pyi")
                if not init.exists():
                    init.write_text("")
        for old in out.glob(".pymavlink-*"):
            old.unlink()
        stamp.touch()
    return out


def run(extra: list[str] | None = None) -> subprocess.CompletedProcess[str]:
    top = package_tree()
    env = {**os.environ, "MYPYPATH": str(pymavlink_stubs(top))}
    cmd = [sys.executable, "-m", "mypy", "--config-file", str(ROOT / "pyproject.toml"),
           "--cache-dir", str(ROOT / "build" / "mypy_cache"), "-p", "skymason", *(extra or [])]
    p = subprocess.run(cmd, cwd=top, capture_output=True, text=True, env=env)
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

"""Dependencies point one way: the product (planner, vehicles) never imports the test harness
(mock_autopilot); what both speak lives in vehicles/ (geo, site_protocol)."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def imports_of(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
    return out


def test_planner_and_vehicles_never_import_the_mock():
    offenders = {}
    for pkg in ("planner", "vehicles"):
        for f in (ROOT / pkg).glob("*.py"):
            bad = sorted(m for m in imports_of(f) if m == "mock_autopilot" or m.startswith("mock_autopilot."))
            if bad:
                offenders[str(f.relative_to(ROOT))] = bad
    assert offenders == {}


def test_planner_has_no_io_or_asyncio():
    for f in (ROOT / "planner").glob("*.py"):
        mods = imports_of(f)
        assert not {"asyncio", "socket", "time"} & mods, f

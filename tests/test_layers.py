"""Dependencies point one way: the product (planner, vehicles, worksite) never imports the test harness
(mock_autopilot); what both speak lives in vehicles/ (geo, site_protocol). Every module is
imported by its name in the one namespace, ``skymason``, and no two modules import each other,
directly or around a circle (counting imports inside functions and under TYPE_CHECKING)."""

import ast
from pathlib import Path

import networkx as nx

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {"skymason": "skymason", "planner": "skymason.planner", "vehicles": "skymason.vehicles",
           "mission": "skymason.mission", "mock_autopilot": "skymason.mock_autopilot", "worksite": "skymason.worksite"}


def imports_of(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}  # (a submodule, if it is one)
    return out


def modules() -> dict[str, Path]:
    """skymason module name -> its source file."""
    out = {}
    for folder, package in FOLDERS.items():
        for f in sorted((ROOT / folder).glob("*.py")):
            out[package if f.stem == "__init__" else f"{package}.{f.stem}"] = f
    return out


def test_planner_and_vehicles_never_import_the_mock():
    offenders = {}
    for name, f in modules().items():
        if name.startswith(("skymason.planner", "skymason.vehicles", "skymason.worksite")):
            bad = sorted(m for m in imports_of(f) if m.startswith("skymason.mock_autopilot"))
            if bad:
                offenders[name] = bad
    assert offenders == {}


def test_planner_has_no_io_or_asyncio():
    for name, f in modules().items():
        if name.startswith("skymason.planner"):
            assert not {"asyncio", "socket", "time"} & imports_of(f), name


def test_every_import_of_our_code_goes_through_the_skymason_namespace():
    bare = ("planner", "vehicles", "mission", "mock_autopilot", "worksite")
    files = [*modules().values(), *sorted((ROOT / "tests").rglob("*.py")), *sorted((ROOT / "bench").glob("*.py")),
             ROOT / "conftest.py"]
    offenders = {str(f.relative_to(ROOT)): sorted(m for m in imports_of(f) if m.split(".")[0] in bare) for f in files}
    assert {f: m for f, m in offenders.items() if m} == {}


def test_no_import_circles():
    mods = modules()
    g = nx.DiGraph()
    for name, f in mods.items():
        if f.stem == "__init__":
            continue  # the packages' __init__ are lazy facades over their modules
        g.add_node(name)
        found = imports_of(f)
        for m in found:
            if m in mods and m != name:
                if mods[m].stem == "__init__" and any(x.startswith(m + ".") and x in mods for x in found):
                    continue  # `from skymason.planner import limits`: the submodule, counted on its own
                assert mods[m].stem != "__init__" or not name.startswith(m + "."), \
                    f"{name} imports its own package's facade {m}: import the defining module instead"
                g.add_edge(name, m)
    cycles = sorted(sorted(c) for c in nx.simple_cycles(g))
    assert cycles == [], cycles


def test_the_public_api_is_lazy_and_complete():
    """``import skymason`` and ``skymason.planner`` do not pull in the runtime (asyncio, the
    MAVLink stacks); every name listed in an ``__all__`` resolves, and says where it lives."""
    import subprocess
    import sys

    probe = ("import sys, skymason, skymason.planner as p; p.CentralizedPlanner; p.load_structure; "
             "print(sorted(m for m in ('asyncio', 'pymavlink', 'mavsdk', 'skymason.mission.runner') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=120).stdout
    assert out.strip() == "[]", out
    import importlib

    for package in ("skymason", *(f"skymason.{s}" for s in ("planner", "vehicles", "mission", "mock_autopilot",
                                                             "worksite"))):
        mod = importlib.import_module(package)
        for name in mod.__all__:
            value = getattr(mod, name)
            assert value is not None, (package, name)
        assert set(mod.__all__) <= set(dir(mod))

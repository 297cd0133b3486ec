"""Every module's doctests, imported by its real name (``skymason.planner.partition``, not
``planner.partition`` from the source folder): the examples in the docstrings are tested."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import skymason

SUBPACKAGES = ("planner", "vehicles", "mission", "mock_autopilot", "worksite")


def _modules() -> list[str]:
    # each subpackage walked through its own __path__: in an editable install the subpackages
    # are mapped from the top-level folders, not found under skymason/
    names = {m.name for m in pkgutil.iter_modules(skymason.__path__, "skymason.")}
    for sub in SUBPACKAGES:
        pkg = importlib.import_module(f"skymason.{sub}")
        names.add(pkg.__name__)
        names.update(m.name for m in pkgutil.iter_modules(pkg.__path__, f"{pkg.__name__}."))
    return sorted(n for n in names if not n.endswith(("__main__", ".pytest_plugin")))


MODULES = _modules()


def test_every_subpackage_is_walked():
    assert {"skymason.planner.partition", "skymason.mission.runner", "skymason.vehicles.base",
            "skymason.mock_autopilot.vehicle"} <= set(MODULES)


@pytest.mark.parametrize("name", MODULES)
def test_doctests(name: str) -> None:
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS, raise_on_error=False, verbose=False, report=True)
    assert result.failed == 0, f"{result.failed} of {result.attempted} doctest examples failed in {name}"


def test_the_package_docstrings_are_tested_too():
    assert doctest.testmod(skymason).attempted >= 1

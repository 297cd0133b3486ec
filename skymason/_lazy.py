"""Lazy re-exports for the package ``__init__`` modules (PEP 562).

Importing :mod:`skymason.planner` must not import the asyncio runtime, nor
``import skymason`` the MAVLink stacks: each public name is imported from its module the
first time it is asked for. Type checkers see the names through the ``TYPE_CHECKING``
imports of each ``__init__``.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(package: str, exports: Mapping[str, str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package``: ``exports`` maps a public name to the
    module (relative to the ``skymason`` root, e.g. ``"planner.structure"``) that defines it."""

    def __getattr__(name: str) -> Any:
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"skymason.{module}"), name)
        globals_of(package)[name] = value  # next time: a plain module attribute
        return value

    def __dir__() -> list[str]:
        return sorted(set(globals_of(package)) | set(exports))

    return __getattr__, __dir__


def globals_of(package: str) -> dict[str, Any]:
    """The namespace of the (already imported) module ``package``."""
    return vars(sys.modules[package])

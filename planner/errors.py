"""Domain exceptions of the planning layer.

Each exception says which input was wrong and why, in words a user can act on; the CLI prints
the message alone, without a traceback.
"""

from __future__ import annotations

__all__ = ["SkymasonError", "StructureError", "PlannerError", "UnknownHeuristicError"]


class SkymasonError(Exception):
    """Base class of every error skymason raises on purpose."""


class StructureError(SkymasonError, ValueError):
    """A structure (built-in, generated or read from a file) breaks a rule.

    ``brick`` names the offending brick id when there is one, ``rule`` is a short machine
    readable name of the rule (``overlap``, ``unsupported``, ``outside-segment``,
    ``unknown-type``, ``duplicate-id``, ``cycle``, ``format``, ...).
    """

    def __init__(self, message: str, *, rule: str, brick: int | None = None, source: str | None = None):
        self.rule = rule
        self.brick = brick
        self.source = source
        self.detail = message
        prefix = f"{source}: " if source else ""
        where = f"brick {brick}: " if brick is not None else ""
        super().__init__(f"{prefix}{where}{message} [rule: {rule}]")


class PlannerError(SkymasonError, RuntimeError):
    """The planner was asked something inconsistent with its state (a protocol error of the caller)."""


class UnknownHeuristicError(SkymasonError, KeyError):
    """A heuristic or policy name that is not registered."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])

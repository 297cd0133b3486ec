"""What an experiment produced (:class:`Experiment`): written by
:mod:`skymason.mission.experiments`, drawn by :mod:`skymason.mission.plots`."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

__all__ = ["Experiment"]


@dataclass
class Experiment:
    """What an experiment produced: its ``settings``, one statistics dict per row
    (``rows``) and, per row, the per-run values behind them (``samples``: metric -> one value
    per seed 0..runs-1, ``None`` for the execution time of a run that did not complete)."""

    name: str
    settings: dict[str, Any]
    rows: list[dict[str, Any]]
    samples: list[dict[str, list[Any]]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {"experiment": self.name, "settings": self.settings, "rows": self.rows, "samples": self.samples}

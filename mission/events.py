"""The mission event log: one JSON object per event, written as JSON Lines.

Every event has ``t`` (mission seconds), ``uav`` (1..N, or ``null`` for mission-wide
events), ``event`` and ``brick`` (or ``null``); some add fields (``risky``, ``reason``,
``attempt``...; ``place_ok`` adds ``confirmed_by``: what confirmed the placement, one of
``sensor``, ``site``, ``grasp_ack``, ``simulated``, ``ack_only``, see
:mod:`skymason.vehicles.grasp`). Event names:

``mission_start``, ``assigned``, ``wait``, ``pick_ok``, ``pick_fail``, ``at_wall``, ``hold``,
``releasing`` (journaled before each release: its outcome follows), ``place_ok``, ``place_fail``, ``dropped``, ``found_placed`` (the slot was already filled), ``reallocated``,
``lost`` (the vehicle went silent: a crash, an outage or a link loss look alike), ``vehicle_error`` (an action failed although the
vehicle answers: it drops its brick and starts again), ``rejoined`` (it answered again), ``go_home``,
``observe`` (communication-less), ``gave_up`` (every one of ``--max-attempts`` grasps or
releases of a brick failed: the UAV retires, its task is re-allocated), ``done`` (the
structure is complete), ``stopped`` (SIGINT/SIGTERM ended the mission),
``setup_failed`` (start-up ended before the mission: ``reason``; vehicles that may have left
the ground are sent home, each with a ``go_home``), ``stalled`` (no UAV
made progress for ``--stall-timeout``: the mission ends), ``resumed`` (a killed mission goes on
from its journal, ``run --resume``), ``separation_loss`` (``uav`` and ``other``: their protected
volumes overlap; ``at_s``, ``distance_m``, ``where``), ``airspace_wait`` (``--deconflict``: the
UAV hovers until its next route, ``to``, is granted; every 10 s while it waits),
``airspace_grant`` (``--deconflict``: a route granted: ``to``, ``route`` (``straight``,
``square``, ``layer N``, ``stage``, ``park``), ``legs``, ``length_m``), ``mission_end``.

A log with a stream writes and flushes each event as it happens: a process killed mid-mission
leaves every event up to its last one on disk.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO, Any

__all__ = ["EventLog", "EVENT_NAMES"]

EVENT_NAMES = frozenset({
    "mission_start", "assigned", "wait", "pick_ok", "pick_fail", "at_wall", "hold", "releasing", "place_ok",
    "place_fail", "dropped", "found_placed", "reallocated", "lost", "vehicle_error", "rejoined", "go_home", "observe", "done", "mission_end",
    "gave_up", "stopped", "stalled", "resumed", "separation_loss", "airspace_wait",
    "airspace_grant", "setup_failed", "grounded",
})


class EventLog:
    """An append-only list of events, optionally streamed to a file as they happen."""

    def __init__(self, stream: IO[str] | None = None) -> None:
        self.records: list[dict[str, Any]] = []
        self._stream = stream
        self.listeners: list[Callable[[dict[str, Any]], None]] = []

    def emit(self, t: float, uav: int | None, event: str, brick: int | None = None, **extra: Any) -> None:
        if event not in EVENT_NAMES:
            raise ValueError(f"unknown event name {event!r}")
        rec = {"t": round(t, 6), "uav": uav, "event": event, "brick": brick}
        if extra:
            rec.update(extra)
        self.records.append(rec)
        if self._stream is not None:
            self._stream.write(json.dumps(rec) + "\n")
            self._stream.flush()
        for listener in self.listeners:
            listener(rec)

    def __iter__(self) -> Iterator[dict[str, Any]]:
        return iter(self.records)

    def __len__(self) -> int:
        return len(self.records)

    def of(self, event: str) -> list[dict[str, Any]]:
        return [r for r in self.records if r["event"] == event]

    def to_jsonl(self) -> str:
        return "".join(json.dumps(r) + "\n" for r in self.records)

    def write(self, path: str | Path) -> None:
        Path(path).write_text(self.to_jsonl(), encoding="utf-8")

"""The mission journal: a durable record of a mission, to resume it after the process died.

``skymason run --journal FILE`` writes every event of the mission (assignments, grasps,
placements, re-allocations, losses...) and every stretch of each UAV's timeline into an
SQLite database as it happens; ``skymason run --resume FILE`` reads it back and continues the
mission: the bricks it placed stay placed (never fetched again), its mission clock goes on
from the last journaled time, and its metrics (makespan, per-UAV counters and timelines,
re-allocations, dropped bricks) cover the whole mission.

Why SQLite in WAL mode, ``synchronous=FULL``: each event is one transaction, committed (and
fsync'ed) before :meth:`Journal.record` returns, so before the runtime acts on what it says
(the robot flies off with an assignment only once the assignment is on disk). A process
killed at any instant leaves a journal that SQLite opens consistent: a transaction is there
whole or not at all, where an append-only text log can end in a torn line. WAL keeps each
commit to one sequential append plus an fsync (about a millisecond on an SSD; a mission
emits a few events per second), lets a reader (a ground station, a script) look at the
journal while the mission writes it, and ``sqlite3`` is in Python's standard library.
Monte Carlo runs keep no journal.

The journal also holds the ``run`` command line that started the mission, so ``--resume``
needs nothing else. Resuming a journal whose mission has ended is refused.
"""

from __future__ import annotations

import json
import sqlite3
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from skymason.planner.errors import SkymasonError
from skymason.mission.metrics import Span, UavStats

__all__ = ["Journal", "JournalError", "Resumed"]

SCHEMA_VERSION = 1


class JournalError(SkymasonError):
    """A journal cannot be created, read or resumed."""


@dataclass
class Resumed:
    """What a journal says of a mission that was cut short (times: mission seconds)."""

    argv: list[str]
    last_t_s: float
    placed: dict[int, tuple[int | None, float]]  # brick -> (uav, time) of its placement
    stats: dict[int, UavStats]
    reallocations: int
    records: list[dict[str, Any]] = field(default_factory=list)
    runs: int = 1  # how many processes have flown this mission so far


class Journal:
    """One mission's journal at ``path`` (see the module docstring).

    :meth:`create` starts a new one (refusing to overwrite a journal), :meth:`open` an
    existing one for ``--resume``. :meth:`record` is an :class:`~skymason.mission.events.EventLog`
    listener; :meth:`record_span` receives the UAVs' timeline stretches.
    """

    def __init__(self, path: str | Path, conn: sqlite3.Connection) -> None:
        self.path = Path(path)
        self._db = conn
        self.frozen = False  # a simulated process death (skymason faults): nothing more is written

    # -- opening ------------------------------------------------------------------------------
    @classmethod
    def create(cls, path: str | Path, argv: list[str]) -> Journal:
        p = Path(path)
        if p.exists() and p.stat().st_size > 0:
            raise JournalError(f"{p}: a journal is already there; resume it with --resume {p}, or choose a new file")
        return cls._init(p, cls._connect(p), argv)

    @classmethod
    def in_memory(cls, argv: list[str]) -> Journal:
        """A journal that lives in this process only (the fault campaign's simulated kills)."""
        return cls._init(Path(":memory:"), sqlite3.connect(":memory:"), argv)

    @classmethod
    def _init(cls, p: Path, db: sqlite3.Connection, argv: list[str]) -> Journal:
        try:
            with db:
                db.execute("CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)")
                db.execute("CREATE TABLE events (seq INTEGER PRIMARY KEY, t REAL NOT NULL, uav INTEGER, "
                           "event TEXT NOT NULL, brick INTEGER, record TEXT NOT NULL)")
                db.execute("CREATE TABLE spans (seq INTEGER PRIMARY KEY, uav INTEGER NOT NULL, state TEXT NOT NULL, "
                           "start_s REAL NOT NULL, end_s REAL NOT NULL, brick INTEGER)")
                db.executemany("INSERT INTO meta VALUES (?, ?)",
                               [("schema", str(SCHEMA_VERSION)), ("argv", json.dumps(argv)), ("runs", "1")])
        except sqlite3.Error as exc:
            db.close()
            raise JournalError(f"{p}: cannot create the journal: {exc}") from None
        return cls(p, db)

    @classmethod
    def open(cls, path: str | Path) -> Journal:
        p = Path(path)
        if not p.is_file():
            raise JournalError(f"{p}: no such journal")
        try:
            db = cls._connect(p)
        except JournalError as exc:
            raise JournalError(f"{p}: not a skymason journal ({str(exc).rsplit(': ', 1)[-1]})") from None
        try:
            meta = dict(db.execute("SELECT key, value FROM meta"))
        except sqlite3.DatabaseError as exc:
            db.close()
            raise JournalError(f"{p}: not a skymason journal ({exc})") from None
        if meta.get("schema") != str(SCHEMA_VERSION):
            db.close()
            raise JournalError(f"{p}: journal schema {meta.get('schema')!r}, this skymason reads {SCHEMA_VERSION}")
        return cls(p, db)

    @staticmethod
    def _connect(p: Path) -> sqlite3.Connection:
        try:
            db = sqlite3.connect(p, check_same_thread=False)
            db.execute("PRAGMA journal_mode=WAL")
            db.execute("PRAGMA synchronous=FULL")
        except sqlite3.Error as exc:
            raise JournalError(f"{p}: cannot open the journal: {exc}") from None
        return db

    # -- writing ------------------------------------------------------------------------------
    def record(self, rec: dict[str, Any]) -> None:
        """Journal one event, durably, before returning."""
        if self.frozen:
            return
        with self._db:
            self._db.execute("INSERT INTO events (t, uav, event, brick, record) VALUES (?, ?, ?, ?, ?)",
                             (rec["t"], rec["uav"], rec["event"], rec["brick"], json.dumps(rec)))

    def record_span(self, uav: int, span: Span) -> None:
        if self.frozen:
            return
        with self._db:
            self._db.execute("INSERT INTO spans (uav, state, start_s, end_s, brick) VALUES (?, ?, ?, ?, ?)",
                             (uav, span.state, span.start_s, span.end_s, span.brick))

    def begin_run(self) -> None:
        """A new process takes the mission over (``--resume``)."""
        with self._db:
            self._db.execute("UPDATE meta SET value = CAST(value AS INTEGER) + 1 WHERE key = 'runs'")

    def close(self) -> None:
        self._db.close()

    # -- reading ------------------------------------------------------------------------------
    def argv(self) -> list[str]:
        (v,) = self._db.execute("SELECT value FROM meta WHERE key = 'argv'").fetchone()
        return list(json.loads(v))

    def records(self) -> list[dict[str, Any]]:
        return [json.loads(r) for (r,) in self._db.execute("SELECT record FROM events ORDER BY seq")]

    def resumed(self) -> Resumed:
        """The state of the mission as journaled; refused if it has ended."""
        recs = self.records()
        if any(r["event"] == "mission_end" for r in recs):
            end = next(r for r in recs if r["event"] == "mission_end")
            raise JournalError(f"{self.path}: this mission has ended ({end.get('reason')}); nothing to resume")
        if not any(r["event"] == "mission_start" for r in recs):
            raise JournalError(f"{self.path}: the mission never started; run it again instead")
        placed: dict[int, tuple[int | None, float]] = {}
        for r in recs:
            if r["event"] == "mission_start":
                for b in r.get("already_placed", []):
                    placed.setdefault(int(b), (None, r["t"]))
            if r["event"] in ("place_ok", "found_placed") and r["brick"] is not None:
                placed.setdefault(int(r["brick"]), (r["uav"], r["t"]))
        stats: dict[int, UavStats] = {}
        counts = Counter((r["uav"], r["event"]) for r in recs if r["uav"] is not None)
        uavs = {int(u) for u, _ in counts}
        for u in uavs:
            st = stats[u] = UavStats(u)
            st.picks = counts[(u, "pick_ok")] + counts[(u, "pick_fail")]
            st.pick_fails = counts[(u, "pick_fail")]
            st.places = counts[(u, "place_ok")] + counts[(u, "place_fail")]
            st.place_fails = counts[(u, "place_fail")]
            st.dropped = counts[(u, "dropped")]
        for uav, state, a, b, brick in self._db.execute("SELECT uav, state, start_s, end_s, brick FROM spans ORDER BY seq"):
            st = stats.setdefault(int(uav), UavStats(int(uav)))
            st.timeline.append(Span(a, b, state, brick))
            if state in ("flying", "picking", "placing"):
                st.active_s += b - a
            elif state in ("holding", "waiting"):
                st.waiting_s += b - a
        last = max((r["t"] for r in recs), default=0.0)
        last = max([last] + [sp.end_s for st in stats.values() for sp in st.timeline])
        runs = int(dict(self._db.execute("SELECT key, value FROM meta"))["runs"])
        return Resumed(self.argv(), last, placed, stats, sum(1 for r in recs if r["event"] == "reallocated"), recs, runs)

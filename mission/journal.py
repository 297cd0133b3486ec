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

The record is the truth, so what is not a journal of this mission is refused, in one line
(:class:`JournalError`), before anything flies:

- a file that is not one (random bytes, empty, another application's SQLite database, a
  truncated or damaged journal), or that cannot be written (read-only, immutable, in a
  read-only directory: resuming appends to it);
- a journal that contradicts its structure (:meth:`Journal.resumed` with the assembly graph):
  an unknown event, brick or UAV id (UAVs are 1..N), a time that is not a finite number of
  seconds or that goes backwards, a brick placed twice, or placed before a brick it depends
  on that no earlier record puts on the wall. The first bad record is named.

Creation is atomic: the journal is built whole in a temporary file next to it and linked into
place, so a process killed while creating it leaves either no journal or a whole one. A
journal whose mission never started (its process died during set-up, before
``mission_start``) may be overwritten by ``--journal``; ``--resume`` says to start it again.

A release is journaled before it is made (``releasing``, written ahead of the gripper
command): a process killed between the release and its ``place_ok`` leaves a release the
journal cannot resolve (:attr:`Resumed.unresolved`), and the resumed mission reconciles it
against the site observation (:func:`~skymason.mission.runner.run_mission`).

A journal is held (an advisory ``flock``) by the one process that writes it: a second
process may not resume or overwrite it while the first one flies.
"""

from __future__ import annotations

import json
import math
import os
import shlex
import sqlite3
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from skymason.planner.errors import SkymasonError
from skymason.mission.events import EVENT_NAMES
from skymason.mission.metrics import Span, UavStats

if TYPE_CHECKING:
    from skymason.planner.assembly_graph import AssemblyGraph

try:
    import fcntl
except ImportError:  # (not POSIX: no lock)
    fcntl = None  # type: ignore[assignment]

__all__ = ["Journal", "JournalError", "Resumed", "SCHEMA_VERSION", "BACKWARDS_S"]

SCHEMA_VERSION = 1

BACKWARDS_S = 1.0
"""How far (mission seconds) a record's time may lie before the latest earlier one: events are
journaled as they happen on one mission clock, so their times never go back; more than this
is a journal that was edited or mixed up."""

_SQLITE_MAGIC = b"SQLite format 3\x00"
_LOST = frozenset({"lost", "crashed", "vehicle_error"})
_OUTCOMES = frozenset({"place_ok", "place_fail", "dropped", "found_placed", "gave_up"}) | _LOST
"""Events by which a UAV's ``releasing`` has its outcome (``lost``/``vehicle_error``: the
release raised; the runtime then treats the brick as the lost UAV's)."""
_LEGACY_EVENTS = frozenset({"crashed"})
"""Event names older journals hold (``crashed`` is now ``lost``)."""
_PLACED = ("place_ok", "found_placed")
_STARTS = ("mission_start", "resumed")
_MAX_STATE_LEN = 32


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
    unresolved: dict[int, tuple[int, float]] = field(default_factory=dict)
    """brick -> (uav, time) of a release journaled (``releasing``) but without its outcome:
    the process died between the gripper command and its ``place_ok``. The brick may be on
    the wall or not: the resumed mission asks the site (:func:`~skymason.mission.runner.run_mission`)."""


def placements(records: list[dict[str, Any]]) -> dict[int, tuple[int | None, float]]:
    """The bricks ``records`` (a journal's, in order) say are on the wall: brick -> (uav,
    mission seconds) of its first ``place_ok`` or ``found_placed``, or of the start
    (``mission_start``, ``resumed``) that found it there (uav ``None``)."""
    placed: dict[int, tuple[int | None, float]] = {}
    for r in records:
        if r["event"] in _STARTS:
            for b in r.get("already_placed") or []:
                placed.setdefault(int(b), (None, r["t"]))
        elif r["event"] in _PLACED and r["brick"] is not None:
            placed.setdefault(int(r["brick"]), (r["uav"], r["t"]))
    return placed


def unresolved_releases(records: list[dict[str, Any]]) -> dict[int, tuple[int, float]]:
    """brick -> (uav, mission seconds) of each ``releasing`` in ``records`` that has no outcome
    (:attr:`Resumed.unresolved`). A later ``resumed`` settles the releases before it: that
    resume reconciled them (it journals ``found_placed`` for those the site showed)."""
    open_: dict[int, tuple[int, float]] = {}  # uav -> (brick, t)
    for r in records:
        ev, u = r["event"], r["uav"]
        if ev == "releasing" and u is not None:
            open_[u] = (r["brick"], r["t"])
        elif ev == "resumed":
            open_.clear()
        elif ev in _OUTCOMES and u in open_:
            if ev in _LOST or r["brick"] == open_[u][0]:
                del open_[u]
    on_wall = placements(records)
    return {b: (u, t) for u, (b, t) in open_.items() if b not in on_wall}


class Journal:
    """One mission's journal at ``path`` (see the module docstring).

    :meth:`create` starts a new one (refusing to overwrite a journal whose mission started),
    :meth:`open` an existing one for ``--resume``. :meth:`record` is an
    :class:`~skymason.mission.events.EventLog` listener; :meth:`record_span` receives the UAVs'
    timeline stretches.
    """

    def __init__(self, path: str | Path, conn: sqlite3.Connection, lock: IO[bytes] | None = None) -> None:
        self.path = Path(path)
        self._db = conn
        self._lock = lock  # the open file that holds the flock, released with it
        self.frozen = False  # a simulated process death (skymason faults): nothing more is written

    # -- opening ------------------------------------------------------------------------------
    @classmethod
    def create(cls, path: str | Path, argv: list[str]) -> Journal:
        """A new journal at ``path`` for the mission started by ``argv``. Refused if a journal
        whose mission started is there, or a file that is not a journal; a journal whose
        mission never started (killed during set-up), or an empty file, is replaced."""
        p = Path(path)
        replace = False
        if p.exists() or p.is_symlink():
            state = _existing(p)
            if state == "started":
                raise JournalError(f"{p}: a journal is already there; resume it with --resume {p}, or choose a new file")
            if state == "ended":
                raise JournalError(f"{p}: the journal of an ended mission is there; choose a new file")
            if state == "damaged":
                raise JournalError(f"{p}: a damaged journal is there (it cannot be resumed either); choose a new file, "
                                   "or move it away")
            if state == "foreign":
                raise JournalError(f"{p}: this file is not a skymason journal; refusing to overwrite it, choose a new file")
            replace = True
        _check_writable_dir(p)
        _remove_stale_builds(p)
        tmp = p.with_name(f".{p.name}.{os.getpid()}.creating")
        try:
            _build(tmp, p, argv)
            if replace:
                held = _hold(p, refuse_as=f"{p}: the journal is in use by another skymason process (a mission "
                                           "setting up); choose a new file")
                try:
                    for side in ("-wal", "-shm"):  # a stale WAL would be replayed into the new database
                        Path(f"{p}{side}").unlink(missing_ok=True)
                    os.replace(tmp, p)
                finally:
                    if held is not None:
                        held.close()
            else:
                try:
                    os.link(tmp, p)  # atomic, and never over a journal another process just made
                except FileExistsError:
                    raise JournalError(f"{p}: a journal appeared there meanwhile (another skymason process?); "
                                       "choose a new file") from None
                except OSError:  # a file system without hard links
                    os.replace(tmp, p)
            _fsync_dir(p.parent)
        except OSError as exc:
            raise JournalError(f"{p}: cannot create the journal: {exc.strerror or exc}") from None
        finally:
            tmp.unlink(missing_ok=True)
        return cls._attach(p)

    @classmethod
    def in_memory(cls, argv: list[str]) -> Journal:
        """A journal that lives in this process only (the fault campaign's simulated kills)."""
        db = sqlite3.connect(":memory:", check_same_thread=False)
        _init_schema(db, argv)
        return cls(Path(":memory:"), db)

    @classmethod
    def open(cls, path: str | Path) -> Journal:
        """The journal at ``path``, for ``--resume``: refused (:class:`JournalError`, one line)
        if it is no skymason journal, is damaged, or cannot be written."""
        p = Path(path)
        if not p.exists():
            raise JournalError(f"{p}: no such journal")
        if not p.is_file():
            raise JournalError(f"{p}: not a journal (not a regular file)")
        kind = _sniff(p)
        if kind == "empty":
            raise JournalError(f"{p}: the file is empty: no mission was journaled in it (its creation was cut "
                               f"short?); start the mission again with --journal {p}")
        if kind != "sqlite":
            raise JournalError(f"{p}: not a skymason journal (not an SQLite database)")
        _check_writable(p)
        return cls._attach(p)

    @classmethod
    def _attach(cls, p: Path) -> Journal:
        """Hold, connect to and check an existing journal file (meta before any write: a
        foreign database is left as it was)."""
        lock = _hold(p, refuse_as=f"{p}: the journal is in use by another skymason process (a mission still "
                                  "running?); stop it first")
        try:
            db = sqlite3.connect(f"{p.resolve().as_uri()}?mode=rw", uri=True, check_same_thread=False)
        except sqlite3.Error as exc:
            if lock is not None:
                lock.close()
            raise JournalError(f"{p}: cannot open the journal: {exc}") from None
        try:
            _check_meta(p, db)
            db.execute("PRAGMA journal_mode=WAL")
            db.execute("PRAGMA synchronous=FULL")
        except sqlite3.Error as exc:
            db.close()
            if lock is not None:
                lock.close()
            raise JournalError(f"{p}: {_db_problem(exc)}") from None
        except JournalError:
            db.close()
            if lock is not None:
                lock.close()
            raise
        return cls(p, db, lock)

    # -- writing ------------------------------------------------------------------------------
    def record(self, rec: dict[str, Any]) -> None:
        """Journal one event, durably, before returning."""
        if self.frozen:
            return
        self._write("INSERT INTO events (t, uav, event, brick, record) VALUES (?, ?, ?, ?, ?)",
                    (rec["t"], rec["uav"], rec["event"], rec["brick"], json.dumps(rec)))

    def record_span(self, uav: int, span: Span) -> None:
        """Journal one stretch of UAV ``uav``'s timeline (mission seconds), durably."""
        if self.frozen:
            return
        self._write("INSERT INTO spans (uav, state, start_s, end_s, brick) VALUES (?, ?, ?, ?, ?)",
                    (uav, span.state, span.start_s, span.end_s, span.brick))

    def begin_run(self) -> None:
        """A new process takes the mission over (``--resume``)."""
        self._write("UPDATE meta SET value = CAST(value AS INTEGER) + 1 WHERE key = 'runs'", ())

    def _write(self, sql: str, args: tuple[Any, ...]) -> None:
        try:
            with self._db:
                self._db.execute(sql, args)
        except sqlite3.Error as exc:
            raise JournalError(f"{self.path}: cannot write to the journal: {exc}") from None

    def close(self) -> None:
        self._db.close()
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    # -- reading ------------------------------------------------------------------------------
    def argv(self) -> list[str]:
        """The ``run`` command line that started the mission (the signing key blanked)."""
        (v,) = self._db.execute("SELECT value FROM meta WHERE key = 'argv'").fetchone()
        return list(json.loads(v))

    def records(self) -> list[dict[str, Any]]:
        """Every journaled event, in order (see :mod:`skymason.mission.events`)."""
        return [rec for _, rec in self._rows()]

    def placements(self) -> dict[int, tuple[int | None, float]]:
        """The bricks the journal says are on the wall (:func:`placements`), ended or not."""
        return placements(self.records())

    def _rows(self) -> list[tuple[int, dict[str, Any]]]:
        """(seq, record) of every event; :class:`JournalError` for a damaged journal or a
        record that is no JSON object with ``t``, ``uav``, ``event``, ``brick`` as its columns."""
        try:
            rows = self._db.execute("SELECT seq, t, uav, event, brick, record FROM events ORDER BY seq").fetchall()
        except sqlite3.Error as exc:
            raise JournalError(f"{self.path}: {_db_problem(exc)}") from None
        out = []
        for seq, t, uav, event, brick, text in rows:
            try:
                rec = json.loads(text)
            except (TypeError, ValueError):
                raise JournalError(f"{self.path}: record {seq} is not a JSON object; the journal is damaged") from None
            if not isinstance(rec, dict) or any(k not in rec for k in ("t", "uav", "event", "brick")):
                raise JournalError(f"{self.path}: record {seq} lacks t, uav, event or brick; the journal is damaged")
            if (rec["uav"], rec["event"], rec["brick"]) != (uav, event, brick) or not _same_t(rec["t"], t):
                raise JournalError(f"{self.path}: record {seq} says {_brief(rec)} but its columns say "
                                   f"t={t} uav={uav} event={event} brick={brick}; the journal was edited")
            out.append((int(seq), rec))
        return out

    def resumed(self, graph: AssemblyGraph | None = None, uavs: int | None = None) -> Resumed:
        """The state of the mission as journaled; refused if it has ended or never started.

        With the structure's ``graph`` and the mission's ``uavs`` (N), every record is first
        checked against them (module docstring): :class:`JournalError` names the first bad one."""
        rows = self._rows()
        recs = [r for _, r in rows]
        end = next((r for r in recs if r["event"] == "mission_end"), None)
        if end is not None:
            raise JournalError(f"{self.path}: this mission has ended ({end.get('reason')}); nothing to resume")
        if not any(r["event"] == "mission_start" for r in recs):
            raise JournalError(f"{self.path}: the mission never started (its process died while setting up); start it "
                               f"again: skymason {shlex.join(self.argv())} (the journal is then overwritten)")
        try:
            spans = self._db.execute("SELECT seq, uav, state, start_s, end_s, brick FROM spans ORDER BY seq").fetchall()
            runs_text = dict(self._db.execute("SELECT key, value FROM meta"))["runs"]
        except (sqlite3.Error, KeyError) as exc:
            raise JournalError(f"{self.path}: {_db_problem(exc) if isinstance(exc, sqlite3.Error) else 'no run count'}"
                               ) from None
        if graph is not None and uavs is not None:
            _check_records(self.path, rows, graph, uavs)
            _check_spans(self.path, spans, graph, uavs)
        placed = placements(recs)
        stats: dict[int, UavStats] = {}
        counts = Counter((r["uav"], r["event"]) for r in recs if r["uav"] is not None)
        for u in {int(u) for u, _ in counts}:
            st = stats[u] = UavStats(u)
            st.picks = counts[(u, "pick_ok")] + counts[(u, "pick_fail")]
            st.pick_fails = counts[(u, "pick_fail")]
            st.places = counts[(u, "place_ok")] + counts[(u, "place_fail")]
            st.place_fails = counts[(u, "place_fail")]
            st.dropped = counts[(u, "dropped")]
        for _, uav, state, a, b, brick in spans:
            st = stats.setdefault(int(uav), UavStats(int(uav)))
            st.timeline.append(Span(a, b, state, brick))
            if state in ("flying", "picking", "placing"):
                st.active_s += b - a
            elif state in ("holding", "waiting"):
                st.waiting_s += b - a
        last = max((r["t"] for r in recs), default=0.0)
        last = max([last] + [sp.end_s for st in stats.values() for sp in st.timeline])
        return Resumed(self.argv(), last, placed, stats, sum(1 for r in recs if r["event"] == "reallocated"), recs,
                       int(runs_text), unresolved_releases(recs))


# -- files --------------------------------------------------------------------------------------
def _sniff(p: Path) -> str:
    """``empty``, ``sqlite`` (an SQLite database, ours or not) or ``other``, by the header."""
    try:
        with p.open("rb") as f:
            head = f.read(len(_SQLITE_MAGIC))
    except OSError as exc:
        raise JournalError(f"{p}: cannot read the journal: {exc.strerror or exc}") from None
    if not head:
        return "empty"
    return "sqlite" if head == _SQLITE_MAGIC else "other"


def _existing(p: Path) -> str:
    """What is at ``p`` for :meth:`Journal.create`: ``unstarted`` (empty, an SQLite database
    without tables, or a journal whose mission never started), ``started``, ``ended``,
    ``damaged`` or ``foreign``."""
    if not p.is_file():
        return "foreign"
    kind = _sniff(p)
    if kind == "empty":
        return "unstarted"
    if kind != "sqlite":
        return "foreign"
    try:
        db = sqlite3.connect(f"{p.resolve().as_uri()}?mode=ro", uri=True)
    except sqlite3.Error:
        return "foreign"
    try:
        tables = {n for (n,) in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        if not tables:
            return "unstarted"
        if not {"meta", "events"} <= tables:
            return "foreign"
        meta = dict(db.execute("SELECT key, value FROM meta"))
        if "schema" not in meta:
            return "foreign"
        if db.execute("SELECT 1 FROM events WHERE event = 'mission_end' LIMIT 1").fetchone():
            return "ended"
        started = db.execute("SELECT 1 FROM events WHERE event = 'mission_start' LIMIT 1").fetchone()
        return "started" if started else "unstarted"
    except sqlite3.Error:
        return "damaged"  # never overwritten
    finally:
        db.close()


_SCHEMA = (
    "CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL)",
    "CREATE TABLE events (seq INTEGER PRIMARY KEY, t REAL NOT NULL, uav INTEGER, event TEXT NOT NULL, "
    "brick INTEGER, record TEXT NOT NULL)",
    "CREATE TABLE spans (seq INTEGER PRIMARY KEY, uav INTEGER NOT NULL, state TEXT NOT NULL, "
    "start_s REAL NOT NULL, end_s REAL NOT NULL, brick INTEGER)",
)


def _init_schema(db: sqlite3.Connection, argv: list[str]) -> None:
    """The tables and the command line, in one transaction (Python's sqlite3 would commit each
    CREATE alone: the transaction is begun explicitly)."""
    level = db.isolation_level
    db.isolation_level = None
    try:
        db.execute("BEGIN")
        for stmt in _SCHEMA:
            db.execute(stmt)
        db.executemany("INSERT INTO meta VALUES (?, ?)",
                       [("schema", str(SCHEMA_VERSION)), ("argv", json.dumps(argv)), ("runs", "1")])
        db.execute("COMMIT")
    except BaseException:
        if db.in_transaction:
            db.execute("ROLLBACK")
        raise
    finally:
        db.isolation_level = level


def _build(tmp: Path, p: Path, argv: list[str]) -> None:
    """The whole new journal ``p`` in ``tmp`` (schema and command line), fsync'ed."""
    tmp.unlink(missing_ok=True)
    try:
        db = sqlite3.connect(tmp)
        try:
            db.execute("PRAGMA synchronous=FULL")
            _init_schema(db, argv)
        finally:
            db.close()
    except sqlite3.Error as exc:
        raise JournalError(f"{p}: cannot create the journal: {exc}") from None
    fd = os.open(tmp, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _remove_stale_builds(p: Path) -> None:
    """Delete the temporary files of journals ``p`` whose creating process died (killed while
    it built one: ``.NAME.PID.creating``)."""
    for f in p.parent.glob(f".{p.name}.*.creating"):
        pid = f.name[len(p.name) + 2:-len(".creating")]
        if not pid.isdigit():
            continue
        try:
            os.kill(int(pid), 0)
            continue  # alive: its own
        except ProcessLookupError:
            pass
        except OSError:  # alive, someone else's
            continue
        f.unlink(missing_ok=True)


def _fsync_dir(d: Path) -> None:
    try:
        fd = os.open(d, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _hold(p: Path, *, refuse_as: str) -> IO[bytes] | None:
    """An open file holding an exclusive ``flock`` on ``p`` (``None`` where there is no
    flock); :class:`JournalError` ``refuse_as`` if another process holds it."""
    if fcntl is None:
        return None
    try:
        f = p.open("rb")
    except OSError as exc:
        raise JournalError(f"{p}: cannot open the journal: {exc.strerror or exc}") from None
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.close()
        raise JournalError(refuse_as) from None
    except OSError:  # a file system without flock: no lock
        pass
    return f


def _check_writable_dir(p: Path) -> None:
    d = p.parent
    if not d.is_dir():
        raise JournalError(f"{p}: no such directory {d}")
    if not os.access(d, os.W_OK | os.X_OK):
        raise JournalError(f"{p}: the directory {d} is read-only (SQLite writes {p.name}-wal and {p.name}-shm "
                           "next to the journal)")


def _check_writable(p: Path) -> None:
    """Resuming appends to the journal and SQLite's WAL lives next to it: both must be writable."""
    if not os.access(p, os.W_OK):
        raise JournalError(f"{p}: the journal is read-only (or immutable), and resuming writes to it: make it "
                           f"writable (chmod u+w {shlex.quote(str(p))}), or resume a copy")
    _check_writable_dir(p)
    for side in ("-wal", "-shm"):
        s = Path(f"{p}{side}")
        if s.exists() and not os.access(s, os.W_OK):
            raise JournalError(f"{p}: its {s.name} is read-only (or immutable), and resuming writes to it")


def _check_meta(p: Path, db: sqlite3.Connection) -> None:
    try:
        tables = {n for (n,) in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    except sqlite3.DatabaseError as exc:
        raise JournalError(f"{p}: {_db_problem(exc)}") from None
    if not {"meta", "events", "spans"} <= tables:
        what = "an empty SQLite database" if not tables else "an SQLite database of another application"
        raise JournalError(f"{p}: not a skymason journal ({what}: no skymason meta, events and spans tables)")
    try:
        meta = dict(db.execute("SELECT key, value FROM meta"))
    except (sqlite3.DatabaseError, ValueError, TypeError) as exc:
        raise JournalError(f"{p}: not a skymason journal (its meta table: {exc})") from None
    if meta.get("schema") != str(SCHEMA_VERSION):
        raise JournalError(f"{p}: journal schema {meta.get('schema')!r}, this skymason reads {SCHEMA_VERSION}")
    try:
        argv = json.loads(meta.get("argv", ""))
    except (TypeError, ValueError):
        argv = None
    if not (isinstance(argv, list) and argv[:1] == ["run"] and all(isinstance(x, str) for x in argv)):
        raise JournalError(f"{p}: the journal's command line is damaged (not a `skymason run ...`)")
    if not str(meta.get("runs", "")).isdigit():
        raise JournalError(f"{p}: the journal's run count is damaged ({meta.get('runs')!r})")


def _db_problem(exc: BaseException) -> str:
    text = str(exc)
    if "malformed" in text or "not a database" in text or "disk I/O" in text:
        return f"the journal is damaged or truncated ({text}); it cannot be resumed (start the mission again " \
               "with --journal on a new file)"
    if "readonly" in text or "read-only" in text:
        return f"the journal cannot be written ({text}); resuming writes to it"
    if "no such table" in text or "no such column" in text:
        return f"not a skymason journal ({text})"
    return f"cannot read the journal ({text})"


# -- the record against the structure ------------------------------------------------------------
def _finite(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _same_t(a: Any, b: Any) -> bool:
    if not (_finite(a) and _finite(b)):
        return not _finite(a)  # (a NaN or a string in the record is refused by the checks)
    return abs(float(a) - float(b)) <= 1e-6


def _brief(rec: dict[str, Any]) -> str:
    return f"{rec.get('event')!r} at t={rec.get('t')!r} s, uav {rec.get('uav')!r}, brick {rec.get('brick')!r}"


def _bad_numbers(rec: dict[str, Any]) -> str | None:
    """The first field holding a non-finite number (NaN, infinity), if any."""
    for k, v in rec.items():
        vals = v if isinstance(v, list) else [v]
        if any(isinstance(x, float) and not math.isfinite(x) for x in vals):
            return k
    return None


def _check_records(path: Path, rows: list[tuple[int, dict[str, Any]]], graph: AssemblyGraph, uavs: int) -> None:
    """Refuse, naming the first, a record that contradicts the structure (module docstring)."""
    bricks = graph.deps
    on_wall: dict[int, tuple[int | None, int]] = {}  # brick -> (uav, seq) that put it there
    released: set[int] = set()
    latest = 0.0
    for i, (seq, r) in enumerate(rows):
        ev, t, u, b = r["event"], r["t"], r["uav"], r["brick"]

        def bad(why: str) -> JournalError:
            return JournalError(f"{path}: record {seq} ({_brief(r)}): {why}; the journal does not match "
                                "the mission, it cannot be resumed")

        if ev not in EVENT_NAMES and ev not in _LEGACY_EVENTS:
            raise bad("no such event")
        if i == 0 and ev != "mission_start":
            raise bad("a journal begins with mission_start")
        if not _finite(t) or t < 0:
            raise bad("its time is not a finite number of mission seconds >= 0")
        if t < latest - BACKWARDS_S:
            raise bad(f"its time goes back {latest - t:.3f} s from the record before (mission time never goes back)")
        latest = max(latest, float(t))
        field_ = _bad_numbers(r)
        if field_ is not None:
            raise bad(f"{field_} is not a finite number")
        if u is not None and (not isinstance(u, int) or isinstance(u, bool) or not 1 <= u <= uavs):
            raise bad(f"no UAV {u!r} in this mission (UAVs 1..{uavs})")
        if b is not None and (not isinstance(b, int) or isinstance(b, bool) or b not in bricks):
            raise bad(f"no brick {b!r} in {graph.structure.name} ({len(bricks)} bricks)")
        if ev in ("releasing", "place_ok", "place_fail", "found_placed", "pick_ok", "pick_fail") and (b is None or u is None):
            raise bad("it names no brick or no UAV")
        if ev in _STARTS:
            already = r.get("already_placed") or []
            if not isinstance(already, list) or any(not isinstance(x, int) or x not in bricks for x in already):
                raise bad(f"already_placed names bricks that are not in {graph.structure.name}")
            for x in already:
                on_wall.setdefault(x, (None, seq))
        elif b is None:
            continue
        elif ev == "releasing":
            released.add(b)
        elif ev == "place_ok":
            if b in on_wall:
                by, at = on_wall[b]
                who = f"UAV {by}" if by is not None else "the start"
                raise bad(f"brick {b} is placed again (record {at}: on the wall already, by {who})")
            missing = sorted(d for d in bricks[b] if d not in on_wall and d not in released)
            if missing:
                raise bad(f"brick {b} is placed before brick {missing[0]} it depends on, which no earlier record "
                          "puts on the wall")
            on_wall[b] = (u, seq)
        elif ev == "found_placed":
            on_wall.setdefault(b, (u, seq))


def _check_spans(path: Path, spans: list[tuple[Any, ...]], graph: AssemblyGraph, uavs: int) -> None:
    for seq, u, state, a, b, brick in spans:
        where = f"{path}: timeline stretch {seq} (UAV {u!r}, {state!r} {a!r}..{b!r} s)"
        if not isinstance(u, int) or not 1 <= u <= uavs:
            raise JournalError(f"{where}: no UAV {u!r} in this mission (UAVs 1..{uavs}); it cannot be resumed")
        if not (isinstance(state, str) and 0 < len(state) <= _MAX_STATE_LEN):
            raise JournalError(f"{where}: not a UAV state; it cannot be resumed")
        if not (_finite(a) and _finite(b) and 0 <= a <= b + 1e-6):
            raise JournalError(f"{where}: not a stretch of finite mission seconds, start <= end; it cannot be resumed")
        if brick is not None and (not isinstance(brick, int) or brick not in graph.deps):
            raise JournalError(f"{where}: no brick {brick!r} in {graph.structure.name}; it cannot be resumed")

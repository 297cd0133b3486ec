"""Input limits: what skymason accepts from a file or a command line, in one place.

Every input is checked against these limits *before* any work is done on it (a file's size
before it is read, a structure's brick count before its geometry is built, the number of UAVs
before a fleet is made), so bad or hostile input is refused with one line naming the file or
option, in bounded time and memory, and never hangs, overflows or exhausts the machine. The
README's "Limits" section lists them; change them here only.

Structure files (YAML, JSON, TOML) and ``gen:`` specs:

- ``MAX_FILE_BYTES``: a structure file is at most 16 MiB (checked with ``stat`` before it
  is opened; only regular files are read). UTF-8 text only (a BOM is allowed).
- ``MAX_NESTING``: lists and mappings nest at most 32 deep (the format needs 4).
- ``MAX_VALUES``: at most 3,000,000 values (scalars, lists, mappings) in a file (JSON and
  TOML: commas, brackets and ``=`` signs are counted before parsing);
  ``MAX_ALIASES``: at most 100 YAML aliases (``*name``), and a value reached through an alias
  counts again towards ``MAX_VALUES`` each time (no "billion laughs"). Duplicate mapping keys
  are refused (YAML would keep the last one silently).
- ``MAX_BRICKS`` bricks (100,000: reading such a file and building its assembly graph takes
  ~10 s and ~0.6 GB), ``MAX_SEGMENTS`` segments, ``MAX_DEPENDENCIES`` expert dependencies, layers
  ``0 .. MAX_LAYER``, brick and segment ids whole numbers ``0 .. MAX_ID``.
- ``MAX_COORD_M``: every local NED coordinate, segment length and brick position within
  100 km of the site origin (``|x| <= 100,000 m``); headings ``|deg| <= 360``; the geodetic
  ``origin`` latitude -90..90, longitude -180..180, altitude ``|alt| <= MAX_ALTITUDE_M``.
- ``MAX_GRIPPER_M``: ``0 < gripper_length_m <= 10 m``.
- ``MAX_NAME_CHARS``: a structure name has at most 200 characters, none of them control
  characters; a ``gen:`` spec or structure path at most ``MAX_SPEC_CHARS``.
- ``MAX_MIX_WEIGHT``: ``gen:`` brick mix weights are finite, ``0 .. 1e6``.

Missions (``skymason run``/``demo``/``partition``/``experiment``, ``mock-autopilot``):

- ``MAX_UAVS``: 1..250 UAVs (they are MAVLink system ids).
- ``MAX_MISSION_S``: every time of the mission (crash and outage times and durations, fault
  margin, thresholds, time-outs) is finite and at most 7 days of mission time.
- ``MAX_ACTION_S``: a pick or place attempt lasts ``0 .. 600 s``; ``MIN_WAIT_S``..``MAX_ACTION_S``
  is the retry delay (``--wait``; a shorter one would spin the planner without time passing).
- ``MIN_SPEED_M_S``..``MAX_SPEED_M_S``: cruise speed 0.01..100 m/s.
- ``MAX_JOBS`` worker processes, ``MAX_RUNS`` Monte Carlo runs per row.
"""

from __future__ import annotations

import math
from collections.abc import Iterable


def dashdash_value(argv: Iterable[object]) -> str | None:
    """The first ``--option=--`` in ``argv``, if any: argparse turns that value into an empty
    list instead of the string ``--``, which no option takes.

    >>> dashdash_value(["run", "--crash=--"])
    '--crash=--'
    """
    for a in argv:
        if isinstance(a, str) and a.startswith("--") and a.endswith("=--") and len(a) > 4:
            return a
    return None


__all__ = [
    "dashdash_value",
    "MAX_FILE_BYTES", "MAX_NESTING", "MAX_VALUES", "MAX_ALIASES", "MAX_BRICKS", "MAX_SEGMENTS", "MAX_DEPENDENCIES", "MAX_PADS",
    "MAX_LAYER", "MAX_ID", "MAX_COORD_M", "MAX_HEADING_DEG", "MAX_ALTITUDE_M", "MAX_GRIPPER_M", "MAX_NAME_CHARS",
    "MAX_SPEC_CHARS", "MAX_MIX_WEIGHT", "MAX_UAVS", "MAX_MISSION_S", "MAX_ACTION_S", "MIN_WAIT_S", "MIN_SPEED_M_S",
    "MAX_SPEED_M_S", "MAX_JOBS", "MAX_RUNS", "check_number", "check_whole", "check_geo", "short",
]

MAX_FILE_BYTES = 16 * 1024 * 1024
MAX_NESTING = 32
MAX_VALUES = 3_000_000
MAX_ALIASES = 100
MAX_BRICKS = 100_000
MAX_SEGMENTS = 10_000
MAX_DEPENDENCIES = 200_000
MAX_PADS = 1_000
"""Pick pads in a structure's stock area (one per UAV of a deconflicted mission)."""
MAX_LAYER = 999
MAX_ID = 2**31 - 1
MAX_COORD_M = 100_000.0
MAX_HEADING_DEG = 360.0
MAX_ALTITUDE_M = 100_000.0
MAX_GRIPPER_M = 10.0
MAX_NAME_CHARS = 200
MAX_SPEC_CHARS = 4096
MAX_MIX_WEIGHT = 1e6

MAX_UAVS = 250
MAX_MISSION_S = 7 * 86_400.0
MAX_ACTION_S = 600.0
MIN_WAIT_S = 0.01
MIN_SPEED_M_S = 0.01
MAX_SPEED_M_S = 100.0
MAX_JOBS = 256
MAX_RUNS = 1_000_000


def short(value: object, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters, safe on huge or deeply nested values (for
    error messages: one line, bounded length).

    >>> short("a" * 100, 10)
    "'aa...aaa'"
    >>> short([1, [2, [3]]])
    '[1, [2, [3]]]'
    """
    import reprlib

    r = reprlib.Repr()
    r.maxlevel, r.maxstring, r.maxother, r.maxlist, r.maxdict = 3, limit, limit, 6, 4
    try:
        text = r.repr(value)
    except (ValueError, RecursionError):  # an int of more digits than Python prints, ...
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[:limit - 3] + "..."


def check_number(value: object, lo: float, hi: float, *, lo_open: bool = False) -> float | None:
    """``value`` as a float if it is a real number (not a bool) in ``lo..hi`` (``lo`` excluded
    with ``lo_open``), else ``None``.

    >>> check_number(3, 0, 10), check_number(float("nan"), 0, 10), check_number(True, 0, 10), check_number(0, 0, 1, lo_open=True)
    (3.0, None, None, None)
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        v = float(value)
    except OverflowError:  # an int beyond float range
        return None
    if not math.isfinite(v) or v > hi or v < lo or (lo_open and v == lo):
        return None
    return v


def check_whole(value: object, lo: int, hi: int) -> int | None:
    """``value`` as an int if it is a whole number in ``lo..hi``: an int (not a bool) or an
    integral float (``3.0``; ``3.5`` is refused, never truncated), else ``None``.

    >>> check_whole(3, 0, 9), check_whole(3.0, 0, 9), check_whole(3.5, 0, 9), check_whole(True, 0, 9), check_whole("3", 0, 9)
    (3, 3, None, None, None)
    """
    if isinstance(value, bool):
        return None
    if isinstance(value, float):
        if not (math.isfinite(value) and value.is_integer()):
            return None
        value = int(value)
    if not isinstance(value, int) or not lo <= value <= hi:
        return None
    return value


def check_geo(lat: float, lon: float, alt: float) -> str | None:
    """What is wrong with a geodetic position (latitude, longitude in degrees, altitude in
    metres AMSL), or ``None`` if it is valid.

    >>> check_geo(47.4, 8.5, 488.0) is None, check_geo(999, 999, 0)
    (True, 'latitude must be -90..90, got 999')
    """
    if check_number(lat, -90.0, 90.0) is None:
        return f"latitude must be -90..90, got {lat}"
    if check_number(lon, -180.0, 180.0) is None:
        return f"longitude must be -180..180, got {lon}"
    if check_number(alt, -MAX_ALTITUDE_M, MAX_ALTITUDE_M) is None:
        return f"altitude must be within {MAX_ALTITUDE_M:,.0f} m of sea level, got {alt}"
    return None

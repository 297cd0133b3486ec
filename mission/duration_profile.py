"""A duration profile: what ``skymason calibrate`` measured on a vehicle, as a file.

The planner's beliefs (completion-time estimates, the paper's Alg. 1-2) and the simulator's
durations come from one :class:`~skymason.planner.durations.DurationModel`. By default it
is constants (2 m/s straight lines, 4.2 s per pick and place attempt); a profile replaces them
with a vehicle's own: its :class:`~skymason.planner.flight_model.FlightModel` (accelerations,
top speeds, settle times per axis group) and its gripper's ACK latencies, from which the
pick and place attempts are timed for the :class:`~skymason.vehicles.flight_profile.FlightProfile`'s
heights (:meth:`DurationProfile.pick_s`, :meth:`DurationProfile.place_s`).

The file is JSON (or YAML, by its suffix ``.yaml``/``.yml``), versioned (``format``,
``version``), with the unit in every number's name and where it was measured
(``measured_on``)::

    {"format": "skymason-duration-profile", "version": 1,
     "measured_on": {"url": "udpin:127.0.0.1:14550", "autopilot": "ardupilot", ...},
     "horizontal": {"speed_m_s": 4.9, "accel_m_s2": 2.4, "settle_s": 0.6, "precise_settle_s": 1.1},
     "vertical": {...}, "gripper": {"grab_s": 0.05, "release_s": 0.05}, "hold_s": 0.1, "takeoff_s": 8.2,
     "heights": {"pick_descent_m": 1.8, "place_descent_m": 1.0},
     "residuals": {...}}

``accel_m_s2`` ``null`` is an instantaneous acceleration. ``pick_s`` and ``place_s`` in the
file are for information (recomputed from the parts and the heights on load). A file that is
not such a profile is refused with one line (:class:`ProfileError`), never a traceback.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from skymason.mission.config import ConfigError, MissionConfig
from skymason.planner.flight_model import AxisModel, FlightModel
from skymason.planner.limits import MAX_ACTION_S, MAX_SPEED_M_S, MIN_SPEED_M_S, short
from skymason.vehicles.flight_profile import FlightProfile

__all__ = ["DurationProfile", "ProfileError", "load_profile", "FORMAT", "VERSION", "pick_descent_m", "place_descent_m"]

FORMAT = "skymason-duration-profile"
VERSION = 1
MAX_FILE_BYTES = 256 * 1024
"""A profile is a few hundred bytes; anything past this is not one."""


class ProfileError(ConfigError):
    """A duration profile file that cannot be used (named, with what is wrong)."""


def pick_descent_m(fp: FlightProfile, hover_m: float = 2.0) -> float:
    """How far a pick descends from the stock hover point to the grasp point, metres."""
    return max(0.0, hover_m - fp.grasp_height_m - fp.gripper_offset_m)


def place_descent_m(fp: FlightProfile) -> float:
    """How far a place descends from the approach point to the release point, metres."""
    return max(0.0, fp.approach_m - fp.release_height_m - fp.gripper_offset_m)


@dataclass(frozen=True)
class DurationProfile:
    """What was measured on one vehicle (module docstring). Seconds, metres, m/s."""

    flight: FlightModel
    grab_s: float
    release_s: float
    takeoff_s: float | None = None
    pick_descent_m: float = 1.8
    place_descent_m: float = 1.0
    measured_on: dict[str, Any] = field(default_factory=dict)
    residuals: dict[str, Any] = field(default_factory=dict)
    hold_s: float = 0.0
    """A place's first goto: to the approach point it has just reached at the transit
    tolerances, now at the precise ones (settled over the slot), seconds."""

    @property
    def pick_s(self) -> float:
        """One pick attempt as a MAVLink vehicle flies it: down to the grasp point (precise),
        the grab's ACK, back up to the hover point."""
        f, d = self.flight, self.pick_descent_m
        return f.leg_s(0.0, d, precise=True) + self.grab_s + f.leg_s(0.0, d)

    @property
    def place_s(self) -> float:
        """One place attempt at the approach point: settling there (:attr:`hold_s`), down to
        the release point (precise), the release's ACK, back up to the approach point."""
        f, d = self.flight, self.place_descent_m
        return self.hold_s + f.leg_s(0.0, d, precise=True) + self.release_s + f.leg_s(0.0, d)

    def apply(self, cfg: MissionConfig) -> MissionConfig:
        """``cfg`` with this vehicle's durations: the flight model, the pick and place attempts,
        and the horizontal top speed as the cruise speed (the bounds' fastest flight). The
        airspace margin, unless ``cfg`` sets one, is a MAVLink vehicle's (1 m, its arrival
        tolerance and tracking): a simulator that predicts this vehicle's mission plans its
        deconfliction as the vehicle's mission does."""
        from skymason.mission.runner import vehicle_margin_m

        return replace(cfg, flight_model=self.flight, cruise_speed_m_s=self.flight.horizontal.speed_m_s,
                       pick_s=self.pick_s, place_s=self.place_s, airspace_margin_m=vehicle_margin_m(cfg))

    # -- the file ---------------------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        def axis(a: AxisModel) -> dict[str, Any]:
            return {"speed_m_s": a.speed_m_s, "accel_m_s2": None if a.inv_accel_s2_m == 0 else a.accel_m_s2,
                    "settle_s": a.settle_s, "precise_settle_s": a.precise_settle_s}

        return {
            "format": FORMAT, "version": VERSION,
            "measured_on": dict(self.measured_on),
            "horizontal": axis(self.flight.horizontal), "vertical": axis(self.flight.vertical),
            "gripper": {"grab_s": self.grab_s, "release_s": self.release_s},
            "hold_s": self.hold_s,
            "takeoff_s": self.takeoff_s,
            "heights": {"pick_descent_m": self.pick_descent_m, "place_descent_m": self.place_descent_m},
            "pick_s": round(self.pick_s, 4), "place_s": round(self.place_s, 4),
            "residuals": dict(self.residuals),
        }

    def save(self, path: str | Path) -> Path:
        p = Path(path)
        doc = self.to_json()
        if p.suffix.lower() in (".yaml", ".yml"):
            import yaml

            text = yaml.safe_dump(doc, sort_keys=False)
        else:
            text = json.dumps(doc, indent=1) + "\n"
        p.write_text(text, encoding="utf-8")
        return p

    @classmethod
    def from_json(cls, doc: object, where: str = "profile") -> DurationProfile:
        """The profile of a parsed file (:class:`ProfileError` naming what is wrong)."""
        def fail(what: str) -> ProfileError:
            return ProfileError(f"--profile {where}: {what}")

        if not isinstance(doc, dict):
            raise fail("not a duration profile (expected a JSON object)")
        if doc.get("format") != FORMAT:
            raise fail(f"not a duration profile (format {short(doc.get('format'))}, expected {FORMAT!r}; "
                       "make one with 'skymason calibrate')")
        version = doc.get("version")
        if version != VERSION or isinstance(version, bool):
            raise fail(f"version {short(version)} is not one this skymason reads ({VERSION}); calibrate again")

        def section(name: str) -> dict[str, Any]:
            v = doc.get(name)
            if not isinstance(v, dict):
                raise fail(f"{name!r} must be an object, got {short(v)}")
            return v

        def number(sec: dict[str, Any], key: str, lo: float, hi: float, name: str, *, null_ok: bool = False) -> float | None:
            v = sec.get(key)
            if v is None and null_ok:
                return None
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and lo <= v <= hi):
                raise fail(f"{name}.{key} must be a number in {lo:g}..{hi:g}, got {short(v)}")
            return float(v)

        def axis(name: str) -> AxisModel:
            sec = section(name)
            speed = number(sec, "speed_m_s", MIN_SPEED_M_S, MAX_SPEED_M_S, name)
            accel = number(sec, "accel_m_s2", 0.01, 1000.0, name, null_ok=True)
            settle = number(sec, "settle_s", -10.0, 60.0, name)
            precise = number(sec, "precise_settle_s", -10.0, 60.0, name)
            assert speed is not None and settle is not None and precise is not None
            return AxisModel(speed, 0.0 if accel is None else 1.0 / accel, settle, precise)

        grip = section("gripper")
        heights = section("heights")
        grab = number(grip, "grab_s", 0.0, MAX_ACTION_S, "gripper")
        release = number(grip, "release_s", 0.0, MAX_ACTION_S, "gripper")
        takeoff = number(doc, "takeoff_s", 0.0, MAX_ACTION_S, "profile", null_ok=True)
        hold = number(doc, "hold_s", 0.0, MAX_ACTION_S, "profile")
        pick_d = number(heights, "pick_descent_m", 0.0, 100.0, "heights")
        place_d = number(heights, "place_descent_m", 0.0, 100.0, "heights")
        measured_on = doc.get("measured_on", {})
        residuals = doc.get("residuals", {})
        if not isinstance(measured_on, dict) or not isinstance(residuals, dict):
            raise fail("'measured_on' and 'residuals' must be objects")
        assert grab is not None and release is not None and hold is not None and pick_d is not None and place_d is not None
        p = cls(FlightModel(axis("horizontal"), axis("vertical")), grab, release, takeoff, pick_d, place_d,
                measured_on, residuals, hold)
        for name, v in (("pick_s", p.pick_s), ("place_s", p.place_s)):
            if not 0.0 <= v <= MAX_ACTION_S:
                raise fail(f"its {name.replace('_s', '')} attempt would take {v:g} s (0..{MAX_ACTION_S:g} s)")
        return p


def load_profile(path: str | Path) -> DurationProfile:
    """Read a profile file (:class:`ProfileError`, one line, for anything that is not one)."""
    p = Path(path)
    where = short(str(path))
    try:
        with open(p, "rb") as f:
            data = f.read(MAX_FILE_BYTES + 1)
    except IsADirectoryError:
        raise ProfileError(f"--profile {where}: is a directory, not a profile file") from None
    except OSError as exc:
        raise ProfileError(f"--profile {where}: cannot read it ({exc.strerror or exc})") from None
    if len(data) > MAX_FILE_BYTES:
        raise ProfileError(f"--profile {where}: larger than {MAX_FILE_BYTES // 1024} KiB, not a duration profile")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise ProfileError(f"--profile {where}: not UTF-8 text, not a duration profile") from None
    if p.suffix.lower() in (".yaml", ".yml"):
        from skymason.planner.bounded_yaml import load_yaml
        from skymason.planner.errors import StructureError

        try:
            doc = load_yaml(text)
        except StructureError as exc:
            raise ProfileError(f"--profile {where}: not valid YAML ({exc})") from None
    else:
        try:
            doc = json.loads(text, parse_constant=lambda c: math.nan)
        except (ValueError, RecursionError) as exc:
            raise ProfileError(f"--profile {where}: not valid JSON ({short(str(exc))})") from None
    try:
        return DurationProfile.from_json(doc, where)
    except ProfileError:
        raise
    except (ValueError, TypeError) as exc:  # a model's own check
        raise ProfileError(f"--profile {where}: {exc}") from None

"""Mission configuration: what to build, with how many UAVs, which strategy, which faults."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Any

from skymason.planner.errors import SkymasonError
from skymason.planner.limits import (MAX_ACTION_S, MAX_MISSION_S, MAX_SPEED_M_S, MAX_UAVS, MIN_SPEED_M_S, MIN_WAIT_S,
                            short)
from skymason.planner.flight_model import FlightModel
from skymason.planner.structure import Structure

__all__ = ["MissionConfig", "CrashSpec", "OutageSpec", "ConfigError", "parse_crash", "parse_outage", "PRESETS",
           "preset"]


class ConfigError(SkymasonError, ValueError):
    """A mission option is out of range or malformed."""


@dataclass(frozen=True, slots=True)
class CrashSpec:
    """UAV ``uav`` (1..N) crashes for good at mission time ``at_s``."""

    uav: int
    at_s: float


@dataclass(frozen=True, slots=True)
class OutageSpec:
    """UAV ``uav`` stops at ``at_s`` for ``duration_s`` seconds, then resumes."""

    uav: int
    at_s: float
    duration_s: float


def parse_crash(text: str) -> CrashSpec:
    """``UAV@SECONDS``, e.g. ``2@60``.

    >>> parse_crash("2@60.5")
    CrashSpec(uav=2, at_s=60.5)
    """
    m = re.fullmatch(rf"\s*(\d{{1,9}})\s*@\s*({_NUMBER})\s*", text)
    if not m:
        raise ConfigError(f"--crash {short(text)}: expected UAV@SECONDS, e.g. 2@60")
    return CrashSpec(int(m[1]), _seconds(m[2], text, "--crash"))


def parse_outage(text: str) -> OutageSpec:
    """``UAV@SECONDS:DURATION``, e.g. ``1@30:45``.

    >>> parse_outage("1@30:45")
    OutageSpec(uav=1, at_s=30.0, duration_s=45.0)
    """
    m = re.fullmatch(rf"\s*(\d{{1,9}})\s*@\s*({_NUMBER})\s*:\s*({_NUMBER})\s*", text)
    if not m:
        raise ConfigError(f"--outage {short(text)}: expected UAV@SECONDS:DURATION, e.g. 1@30:45")
    return OutageSpec(int(m[1]), _seconds(m[2], text, "--outage"), _seconds(m[3], text, "--outage"))


_NUMBER = r"(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?"
"""A number of seconds as the fault options take it: 60, 60.5, .5, 6e1 (no sign, no inf/nan)."""


def _seconds(number: str, text: str, option: str) -> float:
    v = float(number)
    if not v <= MAX_MISSION_S:
        raise ConfigError(f"{option} {short(text)}: times are 0..{MAX_MISSION_S:,.0f} s of mission time")
    return v


PRESETS: dict[str, dict[str, object]] = {
    "paper": {
        "heuristic": "h3", "risky": True, "fault_margin_s": 0.0, "link_timeout_s": None, "progress_reports": False,
        "threshold_s": 5.0, "policy": "uniform", "takeover": "threshold", "wake_on_change": False,
        "deconflict": False,
    },
}
"""Named settings. ``paper``: Umili et al.'s setting, where it differs from skymason's
defaults: h3 with risky allocations; a task not done when its completion belief says is
presumed failed at once (no fault margin), and failures are noticed only through those
beliefs (no link-level detection, no progress reports: robots speak only to ask and to report
a placement); a robot told to wait asks again after a fixed time (section IV-B: no waking at
the planner's next change); the communication-less strategy with the uniform policy,
the threshold takeover and a 5 s threshold; no deconfliction (the paper's experiments
ignore collisions: its UAVs fly through each other, and the summary counts every such
separation loss)."""


def preset(name: str) -> dict[str, object]:
    """The :class:`MissionConfig` fields of the preset ``name`` (ConfigError if unknown)."""
    try:
        return dict(PRESETS[name])
    except KeyError:
        raise ConfigError(f"unknown preset {name!r}; known: {', '.join(sorted(PRESETS))}") from None


@dataclass(frozen=True)
class MissionConfig:
    """Everything a mission run depends on. Same config (and seed), same run.

    Times are mission seconds, speeds metres per second. ``structure`` is a built-in name,
    a ``gen:...`` spec, a file path or a :class:`~skymason.planner.structure.Structure`.
    """

    structure: str | Structure = "icuas2020"
    uavs: int = 3
    strategy: str = "centralized"
    heuristic: str = "h4"
    risky: bool = True
    fail_prob: float = 0.25
    seed: int = 0
    crashes: tuple[CrashSpec, ...] = ()
    outages: tuple[OutageSpec, ...] = ()
    cruise_speed_m_s: float = 2.0
    pick_s: float = 4.2
    place_s: float = 4.2
    wait_s: float = 1.0
    fault_margin_s: float = 30.0
    link_timeout_s: float | None = 3.0
    link_latency_s: float = 0.0
    rejoin_window_s: float = 120.0
    max_mission_s: float | None = None
    max_attempts: int = 20
    stall_timeout_s: float = 240.0
    progress_reports: bool = True
    wake_on_change: bool = True  # centralized: idle robots woken by the planner's changes (False: re-ask every wait_s, as in the paper)
    deconflict: bool = True  # keep UAVs apart (the default; False: --no-deconflict, --preset paper): own pads, granted visits (mission.deconflict)
    watch_separation: bool = True  # simulated runs: watch the protected volumes (costs ~40 % of a run's time)
    separation_m: float = 1.5  # radius of each UAV's protected cylinder, metres
    separation_height_m: float = 2.0  # its height, metres
    airspace_margin_m: float | None = None  # deconfliction's margin over the volumes (None: 0.05 m simulated, 1.0 m MAVLink)
    confirm_place: bool = False
    # communication-less strategy (issue 4)
    threshold_s: float = 5.0
    partition: str = "metis"
    partition_budget_s: float | None = None  # wall-clock seconds the offline partition may search (None: work-bounded only)
    policy: str = "uniform"
    takeover: str = "threshold"
    liveness_s: float = 25.0
    flight_model: FlightModel | None = None  # measured leg durations (skymason calibrate, run --profile); None: straight lines at cruise speed
    options: dict[str, Any] = field(default_factory=dict)

    def validate(self) -> None:
        """Every field within :mod:`skymason.planner.limits` (ConfigError naming the option otherwise)."""
        if not (isinstance(self.uavs, int) and not isinstance(self.uavs, bool) and 1 <= self.uavs <= MAX_UAVS):
            raise ConfigError(f"--uavs: 1..{MAX_UAVS} UAVs (they are MAVLink system ids), got {short(self.uavs)}")
        day = f"{MAX_MISSION_S:,.0f} s"
        # option -> (value, lowest, highest, lowest excluded, what the rule says)
        ranges = {
            "--speed": (self.cruise_speed_m_s, MIN_SPEED_M_S, MAX_SPEED_M_S, False,
                        f"a cruise speed of {MIN_SPEED_M_S}..{MAX_SPEED_M_S:g} m/s"),
            "--wait": (self.wait_s, MIN_WAIT_S, MAX_ACTION_S, False,
                       f"a retry delay of {MIN_WAIT_S}..{MAX_ACTION_S:g} s"),
            "--pick-s": (self.pick_s, 0.0, MAX_ACTION_S, False, f"a pick attempt of 0..{MAX_ACTION_S:g} s"),
            "--place-s": (self.place_s, 0.0, MAX_ACTION_S, False, f"a place attempt of 0..{MAX_ACTION_S:g} s"),
            "--liveness": (self.liveness_s, 0.0, MAX_MISSION_S, True, f"a positive number of seconds, at most {day}"),
            "--fault-margin": (self.fault_margin_s, 0.0, MAX_MISSION_S, False, f"0..{day}"),
            "--threshold": (self.threshold_s, 0.0, MAX_MISSION_S, False, f"0..{day}"),
            "--stall-timeout": (self.stall_timeout_s, 0.0, MAX_MISSION_S, False, f"0..{day}"),
            "--separation-m": (self.separation_m, 0.0, 100.0, True, "0 < radius <= 100 m"),
            "--separation-height-m": (self.separation_height_m, 0.0, 100.0, True, "0 < height <= 100 m"),
            **({"--airspace-margin-m": (self.airspace_margin_m, 0.0, 20.0, False, "0 <= margin <= 20 m")}
               if self.airspace_margin_m is not None else {}),
            "link latency": (self.link_latency_s, 0.0, MAX_MISSION_S, False, f"0..{day}"),
            "rejoin window": (self.rejoin_window_s, 0.0, MAX_MISSION_S, False, f"0..{day}"),
        }
        if self.link_timeout_s is not None:
            ranges["--link-timeout"] = (self.link_timeout_s, 0.0, MAX_MISSION_S, True,
                                        f"a positive number of seconds, at most {day} (0: never)")
        if self.partition_budget_s is not None:
            ranges["--partition-budget"] = (self.partition_budget_s, 0.0, MAX_MISSION_S, False, f"0..{day} of wall time")
        if self.max_mission_s is not None:
            ranges["mission time limit"] = (self.max_mission_s, 0.0, MAX_MISSION_S, True, f"0 < limit <= {day}")
        for name, (v, lo, hi, lo_open, rule) in ranges.items():
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and lo <= v <= hi
            if not ok or (lo_open and v == lo):
                raise ConfigError(f"{name}: must be {rule}, got {short(v)}")
        if not 0.0 <= self.fail_prob < 1.0:
            raise ConfigError(f"--fail-prob: failure probability must be in [0, 1), got {self.fail_prob}")
        crashed: dict[int, float] = {}
        for c in self.crashes:
            if not 1 <= c.uav <= self.uavs:
                raise ConfigError(f"--crash {c.uav}@{c.at_s:g}: names UAV {c.uav}, but UAVs are numbered 1..{self.uavs}")
            if c.uav in crashed:
                raise ConfigError(f"--crash: UAV {c.uav} crashes twice ({c.uav}@{crashed[c.uav]:g} and "
                                  f"{c.uav}@{c.at_s:g}); give one --crash per UAV (a crash is for good)")
            if not (math.isfinite(c.at_s) and 0 <= c.at_s <= MAX_MISSION_S):
                raise ConfigError(f"--crash {c.uav}@{c.at_s}: times are 0..{day} of mission time")
            crashed[c.uav] = c.at_s
        for o in self.outages:
            if not 1 <= o.uav <= self.uavs:
                raise ConfigError(f"--outage {o.uav}@{o.at_s:g}:{o.duration_s:g}: names UAV {o.uav}, but UAVs are "
                                  f"numbered 1..{self.uavs}")
            if not all(math.isfinite(v) and 0 <= v <= MAX_MISSION_S for v in (o.at_s, o.duration_s)) \
                    or o.duration_s <= 0:
                raise ConfigError(f"--outage {o.uav}@{o.at_s}:{o.duration_s}: start 0..{day}, duration > 0 and "
                                  f"at most {day}")
        if not (isinstance(self.max_attempts, int) and self.max_attempts >= 0):
            raise ConfigError(f"--max-attempts must be a whole number >= 0 (0: no cap), got {self.max_attempts!r}")
        if self.strategy not in ("centralized", "decentralized"):
            raise ConfigError(f"unknown strategy {self.strategy!r}: centralized or decentralized")

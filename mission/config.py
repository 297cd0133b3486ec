"""Mission configuration: what to build, with how many UAVs, which strategy, which faults."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

from planner.errors import SkymasonError
from planner.structure import Structure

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
    m = re.fullmatch(r"\s*(\d+)\s*@\s*([0-9.]+)\s*", text)
    if not m:
        raise ConfigError(f"bad crash {text!r}: expected UAV@SECONDS, e.g. 2@60")
    return CrashSpec(int(m[1]), float(m[2]))


def parse_outage(text: str) -> OutageSpec:
    """``UAV@SECONDS:DURATION``, e.g. ``1@30:45``.

    >>> parse_outage("1@30:45")
    OutageSpec(uav=1, at_s=30.0, duration_s=45.0)
    """
    m = re.fullmatch(r"\s*(\d+)\s*@\s*([0-9.]+)\s*:\s*([0-9.]+)\s*", text)
    if not m:
        raise ConfigError(f"bad outage {text!r}: expected UAV@SECONDS:DURATION, e.g. 1@30:45")
    return OutageSpec(int(m[1]), float(m[2]), float(m[3]))


PRESETS: dict[str, dict[str, object]] = {
    "paper": {
        "heuristic": "h3", "risky": True, "fault_margin_s": 0.0, "link_timeout_s": None,
        "threshold_s": 5.0, "policy": "uniform", "takeover": "threshold",
    },
}
"""Named settings. ``paper``: Umili et al.'s setting, where it differs from skymason's
defaults: h3 with risky allocations; a task not done when its completion belief says is
presumed failed at once (no fault margin), and failures are noticed only through those
beliefs (no link-level detection); the communication-less strategy with the uniform policy,
the threshold takeover and a 5 s threshold."""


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
    a ``gen:...`` spec, a file path or a :class:`~planner.structure.Structure`.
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
    confirm_place: bool = False
    # communication-less strategy (issue 4)
    threshold_s: float = 5.0
    partition: str = "metis"
    policy: str = "uniform"
    takeover: str = "threshold"
    liveness_s: float = 25.0
    options: dict = field(default_factory=dict)

    def validate(self) -> None:
        if self.uavs < 1:
            raise ConfigError("need at least one UAV")
        positive = {"cruise speed (--speed)": self.cruise_speed_m_s, "retry delay (--wait)": self.wait_s,
                    "liveness (--liveness)": self.liveness_s}
        if self.link_timeout_s is not None:
            positive["link timeout (--link-timeout)"] = self.link_timeout_s
        non_negative = {"pick duration (--pick-s)": self.pick_s, "place duration (--place-s)": self.place_s,
                        "fault margin (--fault-margin)": self.fault_margin_s, "threshold (--threshold)": self.threshold_s,
                        "link latency": self.link_latency_s, "rejoin window": self.rejoin_window_s,
                        "stall time-out (--stall-timeout)": self.stall_timeout_s}
        for name, v in positive.items():
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"{name} must be a positive number, got {v}")
        for name, v in non_negative.items():
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"{name} must be a number >= 0, got {v}")
        if self.cruise_speed_m_s < 0.01:
            raise ConfigError(f"cruise speed (--speed) of {self.cruise_speed_m_s} m/s is too slow to fly a mission")
        if self.max_mission_s is not None and not self.max_mission_s > 0:
            raise ConfigError("the mission time limit must be positive")
        if not 0.0 <= self.fail_prob < 1.0:
            raise ConfigError(f"failure probability must be in [0, 1), got {self.fail_prob}")
        for c in self.crashes:
            if not 1 <= c.uav <= self.uavs:
                raise ConfigError(f"crash names UAV {c.uav}, but UAVs are numbered 1..{self.uavs}")
        for o in self.outages:
            if not 1 <= o.uav <= self.uavs:
                raise ConfigError(f"outage names UAV {o.uav}, but UAVs are numbered 1..{self.uavs}")
        if not (isinstance(self.max_attempts, int) and self.max_attempts >= 0):
            raise ConfigError(f"--max-attempts must be a whole number >= 0 (0: no cap), got {self.max_attempts!r}")
        if self.strategy not in ("centralized", "decentralized"):
            raise ConfigError(f"unknown strategy {self.strategy!r}: centralized or decentralized")

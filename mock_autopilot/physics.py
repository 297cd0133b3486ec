"""Kinematics of a mock multicopter: a point that flies straight at its setpoint.

Local NED frame, metres, seconds, radians. The ground is flat at ``down = 0`` (the site
origin's altitude); nothing goes below it. While armed the vehicle moves toward its target
with the horizontal speed limit ``horizontal_speed_m_s`` and, independently, the vertical rate
limit ``climb_rate_m_s`` (up) or ``descent_rate_m_s`` (down), stopping exactly on the target.
This is exact for any time step, so the vehicle can be stepped at telemetry deadlines only.
Disarmed, it sits where it is (on the ground). Yaw turns instantly to a requested heading.

Velocity control (:meth:`Kinematics.set_velocity`), per axis group: the horizontal group
(north, east) and the vertical group (down) each either fly to a position target, as above, or
move at a commanded velocity. A commanded velocity is flown as a position target on the far
side of its ray, where the ray leaves the allowed volume (the ``max_range_m`` circle for the
horizontal group, the ground or ``max_height_m`` for the vertical one), at exactly the
commanded speed; so it stays straight-line, exact for any time step, and stops at those
limits. :meth:`Kinematics.stop_velocity` stops the velocity groups where they are (a setpoint
timeout); a yaw rate (``yaw_rate``, rad/s) turns the heading linearly in time while armed.
:meth:`Kinematics.set_target` and :meth:`Kinematics.hold` end velocity control and the yaw rate.

Limits: the speeds are capped by ``max_speed_m_s`` (horizontal) and ``max_vertical_m_s``, and
targets are kept within ``max_range_m`` horizontally of the origin and ``max_height_m`` above
the ground (a non-finite coordinate keeps the current one), whatever a command asks for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from skymason.mock_autopilot.errors import ConfigError

__all__ = ["Kinematics", "Motion", "GROUND_DOWN_M", "ON_GROUND_TOLERANCE_M", "TILT_PER_M_S", "MAX_YAW_RATE_RAD_S"]

GROUND_DOWN_M = 0.0
"""``down`` of the ground everywhere, metres."""
ON_GROUND_TOLERANCE_M = 0.02
"""A vehicle lower than this above the ground counts as on the ground, metres."""
_TILT_PER_MPS = math.radians(3.0)
TILT_PER_M_S = _TILT_PER_MPS
"""Tilt of the reported attitude per m/s of horizontal velocity, radians (and the inverse
model of attitude setpoints: a tilt of ``TILT_PER_M_S`` asks for 1 m/s)."""
MAX_YAW_RATE_RAD_S = math.radians(200.0)
"""Fastest commanded yaw rate (PX4 ``MC_YAWRATE_MAX``), rad/s."""
_FAR_M = 1.0e7
"""How far a velocity ray's target lies when the horizontal range is unlimited, metres."""


def _check_speed(name: str, v: float) -> float:
    if not (math.isfinite(v) and v > 0):
        raise ConfigError(f"{name} must be a positive number of m/s, got {v!r}")
    return float(v)


@dataclass(frozen=True, slots=True)
class Motion:
    """One kinematic command (local NED, m, m/s, rad, rad/s), per axis group: the horizontal
    group flies to ``ne`` or moves at ``vel_ne`` (``vel_ne`` wins), the vertical group to
    ``down`` or at ``vel_d``; a group with neither holds where the vehicle is. ``yaw`` turns to a
    heading at once; else ``yaw_rate`` turns at a rate (capped at :data:`MAX_YAW_RATE_RAD_S`)."""

    ne: tuple[float, float] | None = None
    vel_ne: tuple[float, float] | None = None
    down: float | None = None
    vel_d: float | None = None
    yaw: float | None = None
    yaw_rate: float | None = None

    @property
    def is_position(self) -> bool:
        """True if the command is positions (and a heading) only: nothing to time out."""
        return self.vel_ne is None and self.vel_d is None and self.yaw_rate is None


class Kinematics:
    """Position, velocity and setpoint of one vehicle (local NED metres, m/s, radians)."""

    __slots__ = (
        "north", "east", "down", "yaw", "vn", "ve", "vd", "tn", "te", "td",
        "horizontal_speed_m_s", "climb_rate_m_s", "descent_rate_m_s", "speed_override_m_s",
        "max_speed_m_s", "max_vertical_m_s", "max_range_m", "max_height_m",
        "vel_ne", "vel_d", "yaw_rate",
    )

    def __init__(self, north: float, east: float, down: float = GROUND_DOWN_M, *, yaw: float = 0.0,
                 horizontal_speed_m_s: float = 2.0, climb_rate_m_s: float = 1.0, descent_rate_m_s: float = 1.0):
        self.north, self.east, self.down = float(north), float(east), min(float(down), GROUND_DOWN_M)
        self.yaw = float(yaw)
        self.vn = self.ve = self.vd = 0.0
        self.tn, self.te, self.td = self.north, self.east, self.down
        self.horizontal_speed_m_s = _check_speed("horizontal speed", horizontal_speed_m_s)
        self.climb_rate_m_s = _check_speed("climb rate", climb_rate_m_s)
        self.descent_rate_m_s = _check_speed("descent rate", descent_rate_m_s)
        self.speed_override_m_s: float | None = None
        self.max_speed_m_s = math.inf
        self.max_vertical_m_s = math.inf
        self.max_range_m = math.inf
        self.max_height_m = math.inf
        self.vel_ne: tuple[float, float] | None = None  # commanded horizontal velocity (None: position target)
        self.vel_d: float | None = None  # commanded vertical velocity, m/s down (None: position target)
        self.yaw_rate = 0.0  # rad/s

    # -- setpoint -----------------------------------------------------------------------
    def set_target(self, north: float, east: float, down: float, yaw: float | None = None) -> None:
        """Fly to ``(north, east, down)`` metres; ``down`` is clamped to the ground and to
        ``max_height_m``, the horizontal point to ``max_range_m`` from the origin; a
        non-finite coordinate keeps the current one. ``yaw`` radians or ``None``."""
        n = float(north) if math.isfinite(north) else self.north
        e = float(east) if math.isfinite(east) else self.east
        d = float(down) if math.isfinite(down) else self.down
        r = math.hypot(n, e)
        if r > self.max_range_m:
            n, e = n * self.max_range_m / r, e * self.max_range_m / r
        self.tn, self.te, self.td = n, e, max(-self.max_height_m, min(d, GROUND_DOWN_M))
        self.vel_ne = self.vel_d = None
        self.yaw_rate = 0.0
        if yaw is not None and math.isfinite(yaw):
            self.yaw = _wrap(yaw)

    def set_velocity(self, ne: tuple[float, float] | None, down: float | None) -> None:
        """Move at ``ne = (north, east)`` m/s horizontally and ``down`` m/s vertically; a group
        given as ``None`` keeps its position target. Speeds are capped by ``max_speed_m_s`` and
        ``max_vertical_m_s``; the motion stops at the range circle, the ground and the ceiling.
        Non-finite values count as 0. Call after :meth:`set_target` (which ends velocity control)."""
        if ne is not None:
            vn, ve = (float(v) if math.isfinite(v) else 0.0 for v in ne)
            sp = math.hypot(vn, ve)
            if sp > self.max_speed_m_s:
                vn, ve, sp = vn * self.max_speed_m_s / sp, ve * self.max_speed_m_s / sp, self.max_speed_m_s
            self.tn, self.te = self.north, self.east
            self.vel_ne = None
            if sp > 0.0:
                un, ue = vn / sp, ve / sp
                if math.isfinite(self.max_range_m):  # where the ray leaves the range circle
                    b = self.north * un + self.east * ue
                    c = self.north ** 2 + self.east ** 2 - self.max_range_m ** 2
                    disc = b * b - c
                    dist = max(0.0, -b + math.sqrt(disc)) if disc > 0.0 else 0.0
                else:
                    dist = _FAR_M
                if dist > 0.0:
                    self.tn, self.te = self.north + un * dist, self.east + ue * dist
                    self.vel_ne = (vn, ve)
        if down is not None:
            vd = float(down) if math.isfinite(down) else 0.0
            vd = max(-self.max_vertical_m_s, min(vd, self.max_vertical_m_s))
            self.td = self.down
            self.vel_d = None
            if vd != 0.0:
                td = GROUND_DOWN_M if vd > 0.0 else -min(self.max_height_m, _FAR_M)
                if td != self.down:
                    self.td, self.vel_d = td, vd

    def fly(self, m: Motion) -> None:
        """Fly the command ``m`` (see :class:`Motion`), from where the vehicle is now."""
        n, e = m.ne if m.ne is not None else (self.north, self.east)
        self.set_target(n, e, m.down if m.down is not None else self.down, m.yaw)
        if m.vel_ne is not None or m.vel_d is not None:
            self.set_velocity(m.vel_ne, m.vel_d)
        if m.yaw is None and m.yaw_rate is not None and math.isfinite(m.yaw_rate):
            self.yaw_rate = max(-MAX_YAW_RATE_RAD_S, min(float(m.yaw_rate), MAX_YAW_RATE_RAD_S))

    def stop_velocity(self) -> None:
        """End velocity control and the yaw rate: the velocity groups hold where they are; a
        group flying to a position target keeps it."""
        if self.vel_ne is not None:
            self.tn, self.te = self.north, self.east
            self.vel_ne = None
        if self.vel_d is not None:
            self.td = self.down
            self.vel_d = None
        self.yaw_rate = 0.0

    @property
    def velocity_control(self) -> bool:
        """True while a group moves at a commanded velocity or the heading turns at a rate."""
        return self.vel_ne is not None or self.vel_d is not None or self.yaw_rate != 0.0

    def hold(self) -> None:
        """Stop where the vehicle is."""
        self.tn, self.te, self.td = self.north, self.east, self.down
        self.vn = self.ve = self.vd = 0.0
        self.vel_ne = self.vel_d = None
        self.yaw_rate = 0.0

    @property
    def h_speed(self) -> float:
        return min(self.speed_override_m_s or self.horizontal_speed_m_s, self.max_speed_m_s)

    def _h_rate(self) -> float:
        ne = self.vel_ne
        return math.hypot(ne[0], ne[1]) if ne is not None else self.h_speed

    def _v_rate(self, dz: float) -> float:
        if self.vel_d is not None:
            return abs(self.vel_d)
        return min(self.descent_rate_m_s if dz > 0 else self.climb_rate_m_s, self.max_vertical_m_s)

    # -- queries ------------------------------------------------------------------------
    @property
    def on_ground(self) -> bool:
        return self.down >= GROUND_DOWN_M - ON_GROUND_TOLERANCE_M

    @property
    def height_m(self) -> float:
        """Height above the ground, metres."""
        return GROUND_DOWN_M - self.down

    def distance_to_target(self) -> float:
        return math.sqrt((self.tn - self.north) ** 2 + (self.te - self.east) ** 2 + (self.td - self.down) ** 2)

    def time_to_target(self) -> float:
        """Seconds until the target is reached at the current limits (0 if there)."""
        h = math.hypot(self.tn - self.north, self.te - self.east)
        dz = self.td - self.down
        v = abs(dz) / self._v_rate(dz) if dz else 0.0
        return max(h / self._h_rate() if h else 0.0, v)

    def at_target(self, tol_m: float = 1e-6) -> bool:
        return self.distance_to_target() <= tol_m

    # -- integration --------------------------------------------------------------------
    def step(self, dt: float, armed: bool) -> None:
        """Advance ``dt`` seconds. Disarmed vehicles do not move."""
        if dt <= 0.0:
            return
        if not armed:
            self.vn = self.ve = self.vd = 0.0
            return
        if self.yaw_rate:
            self.yaw = _wrap(self.yaw + self.yaw_rate * dt)
        dn = self.tn - self.north
        de = self.te - self.east
        h = math.hypot(dn, de)
        if h > 0.0:
            move = min(h, self._h_rate() * dt)
            f = move / h
            self.north = self.tn if move == h else self.north + dn * f
            self.east = self.te if move == h else self.east + de * f
            self.vn = dn * f / dt
            self.ve = de * f / dt
        else:
            self.vn = self.ve = 0.0
        if self.vel_ne is not None and self.north == self.tn and self.east == self.te:
            self.vel_ne = None  # the ray ended at the range limit
        dz = self.td - self.down
        if dz != 0.0:
            mz = min(abs(dz), self._v_rate(dz) * dt)
            self.down = self.td if mz == abs(dz) else self.down + math.copysign(mz, dz)
            self.vd = math.copysign(mz, dz) / dt
        else:
            self.vd = 0.0
        if self.vel_d is not None and self.down == self.td:
            self.vel_d = None  # the ground or the ceiling

    def attitude(self) -> tuple[float, float]:
        """``(roll, pitch)`` radians, a small tilt proportional to the body-frame velocity."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        fwd = self.vn * c + self.ve * s
        right = -self.vn * s + self.ve * c
        return right * _TILT_PER_MPS, -fwd * _TILT_PER_MPS


def _wrap(angle: float) -> float:
    """``angle`` in (-pi, pi], radians."""
    return math.atan2(math.sin(angle), math.cos(angle))

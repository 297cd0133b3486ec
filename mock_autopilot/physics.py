"""Kinematics of a mock multicopter: a point that flies straight at its setpoint.

Local NED frame, metres, seconds, radians. The ground is flat at ``down = 0`` (the site
origin's altitude); nothing goes below it. While armed the vehicle moves toward its target
with the horizontal speed limit ``horizontal_speed_m_s`` and, independently, the vertical rate
limit ``climb_rate_m_s`` (up) or ``descent_rate_m_s`` (down), stopping exactly on the target.
This is exact for any time step, so the vehicle can be stepped at telemetry deadlines only.
Disarmed, it sits where it is (on the ground). Yaw turns instantly to a requested heading.

Limits: the speeds are capped by ``max_speed_m_s`` (horizontal) and ``max_vertical_m_s``, and
targets are kept within ``max_range_m`` horizontally of the origin and ``max_height_m`` above
the ground (a non-finite coordinate keeps the current one), whatever a command asks for.
"""

from __future__ import annotations

import math

from skymason.mock_autopilot.errors import ConfigError

__all__ = ["Kinematics", "GROUND_DOWN_M", "ON_GROUND_TOLERANCE_M"]

GROUND_DOWN_M = 0.0
"""``down`` of the ground everywhere, metres."""
ON_GROUND_TOLERANCE_M = 0.02
"""A vehicle lower than this above the ground counts as on the ground, metres."""
_TILT_PER_MPS = math.radians(3.0)


def _check_speed(name: str, v: float) -> float:
    if not (math.isfinite(v) and v > 0):
        raise ConfigError(f"{name} must be a positive number of m/s, got {v!r}")
    return float(v)


class Kinematics:
    """Position, velocity and setpoint of one vehicle (local NED metres, m/s, radians)."""

    __slots__ = (
        "north", "east", "down", "yaw", "vn", "ve", "vd", "tn", "te", "td",
        "horizontal_speed_m_s", "climb_rate_m_s", "descent_rate_m_s", "speed_override_m_s",
        "max_speed_m_s", "max_vertical_m_s", "max_range_m", "max_height_m",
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
        if yaw is not None and math.isfinite(yaw):
            self.yaw = math.atan2(math.sin(yaw), math.cos(yaw))

    def hold(self) -> None:
        """Stop where the vehicle is."""
        self.tn, self.te, self.td = self.north, self.east, self.down
        self.vn = self.ve = self.vd = 0.0

    @property
    def h_speed(self) -> float:
        return min(self.speed_override_m_s or self.horizontal_speed_m_s, self.max_speed_m_s)

    def _v_rate(self, dz: float) -> float:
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
        v = abs(dz) / self._v_rate(dz)
        return max(h / self.h_speed, v)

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
        dn = self.tn - self.north
        de = self.te - self.east
        h = math.hypot(dn, de)
        if h > 0.0:
            move = min(h, self.h_speed * dt)
            f = move / h
            self.north = self.tn if move == h else self.north + dn * f
            self.east = self.te if move == h else self.east + de * f
            self.vn = dn * f / dt
            self.ve = de * f / dt
        else:
            self.vn = self.ve = 0.0
        dz = self.td - self.down
        if dz != 0.0:
            mz = min(abs(dz), self._v_rate(dz) * dt)
            self.down = self.td if mz == abs(dz) else self.down + math.copysign(mz, dz)
            self.vd = math.copysign(mz, dz) / dt
        else:
            self.vd = 0.0

    def attitude(self) -> tuple[float, float]:
        """``(roll, pitch)`` radians, a small tilt proportional to the body-frame velocity."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        fwd = self.vn * c + self.ve * s
        right = -self.vn * s + self.ve * c
        return right * _TILT_PER_MPS, -fwd * _TILT_PER_MPS

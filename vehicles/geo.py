"""Local NED <-> geodetic conversion around a site origin.

The adapters and the mock autopilot must agree on this math, so it lives here, with the
adapters (the product; the mock, a test harness, imports it), and nothing else in the
project should re-derive it. The projection is PX4's ``map_projection``: an azimuthal
equidistant projection on a sphere of radius :data:`EARTH_RADIUS_M` centred on the origin.
It is exact at the origin, invertible, and within millimetres of WGS84 over a construction
site (a few hundred metres).

Frames and units: local NED (north, east, down) in metres relative to the origin, ``down``
positive towards the ground (a point 2 m above the origin has ``down = -2``); latitude and
longitude in degrees (WGS84); altitude in metres above mean sea level (AMSL), so
``alt = origin.alt_m - down``.

>>> o = GeoOrigin(47.397742, 8.545594, 488.0)
>>> p = ned_to_global(o, (10.0, -5.0, -2.0))
>>> round(p.alt_m, 3)
490.0
>>> n, e, d = global_to_ned(o, p.lat_deg, p.lon_deg, p.alt_m)
>>> round(n, 6), round(e, 6), round(d, 6)
(10.0, -5.0, -2.0)
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

__all__ = [
    "EARTH_RADIUS_M",
    "GeoOrigin",
    "GlobalPosition",
    "LocalNed",
    "DEFAULT_HOME",
    "ned_to_global",
    "global_to_ned",
]

EARTH_RADIUS_M = 6371000.0
"""Sphere radius used by PX4's map projection, metres."""


class GeoOrigin(NamedTuple):
    """A geodetic origin: latitude and longitude in degrees, altitude in metres AMSL."""

    lat_deg: float
    lon_deg: float
    alt_m: float


class GlobalPosition(NamedTuple):
    """A geodetic position: latitude/longitude in degrees, altitude in metres AMSL."""

    lat_deg: float
    lon_deg: float
    alt_m: float


class LocalNed(NamedTuple):
    """A point in the local NED frame, metres (a plain tuple, so ``Ned(*p)`` works)."""

    north_m: float
    east_m: float
    down_m: float


DEFAULT_HOME = GeoOrigin(47.397742, 8.545594, 488.0)
"""PX4 SITL's default home (Zurich): the default site origin of a mock fleet."""


def _ned_tuple(ned: Any) -> tuple[float, float, float]:
    if hasattr(ned, "north_m"):
        return float(ned.north_m), float(ned.east_m), float(ned.down_m)
    n, e, d = ned
    return float(n), float(e), float(d)


def ned_to_global(origin: GeoOrigin | tuple[float, float, float], ned: Any) -> GlobalPosition:
    """Geodetic position of the local NED point ``ned`` (metres) around ``origin``.

    ``ned`` is a ``(north_m, east_m, down_m)`` tuple or any object with those attributes
    (e.g. ``skymason.planner.geometry.Ned``). Returns degrees and metres AMSL.
    """
    lat0_deg, lon0_deg, alt0 = origin
    north, east, down = _ned_tuple(ned)
    lat0 = math.radians(lat0_deg)
    lon0 = math.radians(lon0_deg)
    x = north / EARTH_RADIUS_M
    y = east / EARTH_RADIUS_M
    c = math.sqrt(x * x + y * y)
    if c > 1e-15:
        sin_c = math.sin(c)
        cos_c = math.cos(c)
        lat = math.asin(cos_c * math.sin(lat0) + x * sin_c * math.cos(lat0) / c)
        lon = lon0 + math.atan2(y * sin_c, c * math.cos(lat0) * cos_c - x * math.sin(lat0) * sin_c)
    else:
        lat, lon = lat0, lon0
    lon_deg = math.degrees(lon)
    if not -180.0 <= lon_deg <= 180.0:  # across the antimeridian: MAVLink wants -180..180 (int32 degE7)
        lon_deg = (lon_deg + 180.0) % 360.0 - 180.0
    return GlobalPosition(math.degrees(lat), lon_deg, alt0 - down)


def global_to_ned(
    origin: GeoOrigin | tuple[float, float, float], lat_deg: float, lon_deg: float, alt_m: float
) -> LocalNed:
    """Local NED coordinates (metres) of a geodetic position around ``origin``.

    ``lat_deg``/``lon_deg`` in degrees, ``alt_m`` in metres AMSL. Inverse of
    :func:`ned_to_global`.
    """
    lat0_deg, lon0_deg, alt0 = origin
    lat0 = math.radians(lat0_deg)
    lon0 = math.radians(lon0_deg)
    lat = math.radians(lat_deg)
    lon = math.radians(lon_deg)
    sin_lat0, cos_lat0 = math.sin(lat0), math.cos(lat0)
    sin_lat, cos_lat = math.sin(lat), math.cos(lat)
    cos_d_lon = math.cos(lon - lon0)
    arg = max(-1.0, min(1.0, sin_lat0 * sin_lat + cos_lat0 * cos_lat * cos_d_lon))
    c = math.acos(arg)
    k = 1.0 if abs(c) < 1e-12 else c / math.sin(c)
    north = k * (cos_lat0 * sin_lat - sin_lat0 * cos_lat * cos_d_lon) * EARTH_RADIUS_M
    east = k * cos_lat * math.sin(lon - lon0) * EARTH_RADIUS_M
    return LocalNed(north, east, alt0 - alt_m)

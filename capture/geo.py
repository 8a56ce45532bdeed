"""WGS84 <-> local East-North-Up, exact (through ECEF), as the contract's ``enu``."""

from __future__ import annotations

import math

import numpy as np

_A = 6378137.0
_F = 1 / 298.257223563
_E2 = _F * (2 - _F)


def geodetic_to_ecef(lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    n = _A / math.sqrt(1 - _E2 * math.sin(lat) ** 2)
    return np.array([
        (n + alt_m) * math.cos(lat) * math.cos(lon),
        (n + alt_m) * math.cos(lat) * math.sin(lon),
        (n * (1 - _E2) + alt_m) * math.sin(lat),
    ])


def ecef_to_geodetic(xyz: np.ndarray) -> tuple[float, float, float]:
    x, y, z = (float(v) for v in xyz)
    lon = math.atan2(y, x)
    p = math.hypot(x, y)
    lat = math.atan2(z, p * (1 - _E2))
    for _ in range(6):
        n = _A / math.sqrt(1 - _E2 * math.sin(lat) ** 2)
        alt = p / math.cos(lat) - n
        lat = math.atan2(z, p * (1 - _E2 * n / (n + alt)))
    n = _A / math.sqrt(1 - _E2 * math.sin(lat) ** 2)
    alt = p / math.cos(lat) - n
    return math.degrees(lat), math.degrees(lon), alt


def _r_enu_ecef(lat_deg: float, lon_deg: float) -> np.ndarray:
    lat, lon = math.radians(lat_deg), math.radians(lon_deg)
    sl, cl = math.sin(lat), math.cos(lat)
    so, co = math.sin(lon), math.cos(lon)
    return np.array([[-so, co, 0.0], [-sl * co, -sl * so, cl], [cl * co, cl * so, sl]])


class EnuFrame:
    """The ``enu`` frame anchored at an origin (lat, lon in degrees; alt above MSL).

    Altitudes are treated as ellipsoidal heights; over a survey of a few km
    the difference to MSL is a constant offset that cancels in ``enu``.
    """

    def __init__(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        self.lat_deg, self.lon_deg, self.alt_m = lat_deg, lon_deg, alt_m
        self._origin = geodetic_to_ecef(lat_deg, lon_deg, alt_m)
        self._r = _r_enu_ecef(lat_deg, lon_deg)

    def to_enu(self, lat_deg: float, lon_deg: float, alt_m: float) -> np.ndarray:
        return self._r @ (geodetic_to_ecef(lat_deg, lon_deg, alt_m) - self._origin)

    def to_geodetic(self, enu_m: np.ndarray) -> tuple[float, float, float]:
        return ecef_to_geodetic(self._r.T @ np.asarray(enu_m, dtype=float) + self._origin)

    def transform_to(self, other: EnuFrame) -> tuple[np.ndarray, np.ndarray]:
        """(R, t) with ``p_other = R @ p_self + t`` for points of this frame."""
        R = other._r @ self._r.T
        return R, other._r @ (self._origin - other._origin)

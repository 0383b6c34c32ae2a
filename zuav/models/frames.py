"""Rotations and geodetic conversions.

World frame ENU (x east, y north, z up) on a local tangent plane at the scenario's geodetic origin;
body frame FLU (x forward, y left, z up). Euler angles are Z-Y-X (yaw about world z, then pitch about
the new y, then roll about body x): R = Rz(yaw) Ry(pitch) Rx(roll) maps body vectors to world vectors.
With FLU, positive pitch tilts the nose down and accelerates the vehicle forward (DESIGN.md §4).
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True)
def euler_to_rotation(roll: float, pitch: float, yaw: float, out: np.ndarray) -> None:
    """Write R = Rz(yaw) Ry(pitch) Rx(roll) (body FLU -> world ENU) into ``out`` (3, 3)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    out[0, 0] = cy * cp
    out[0, 1] = cy * sp * sr - sy * cr
    out[0, 2] = cy * sp * cr + sy * sr
    out[1, 0] = sy * cp
    out[1, 1] = sy * sp * sr + cy * cr
    out[1, 2] = sy * sp * cr - cy * sr
    out[2, 0] = -sp
    out[2, 1] = cp * sr
    out[2, 2] = cp * cr


@numba.njit(cache=True)
def rotation_to_euler(r: np.ndarray) -> tuple[float, float, float]:
    """Inverse of :func:`euler_to_rotation` (roll, pitch, yaw), pitch in [-pi/2, pi/2]."""
    s = -r[2, 0]
    if s > 1.0:
        s = 1.0
    elif s < -1.0:
        s = -1.0
    pitch = math.asin(s)
    roll = math.atan2(r[2, 1], r[2, 2])
    yaw = math.atan2(r[1, 0], r[0, 0])
    return roll, pitch, yaw


@numba.njit(cache=True)
def wrap_pi(angle: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@numba.njit(cache=True)
def _rotations(euler, out):
    for i in range(euler.shape[0]):
        euler_to_rotation(euler[i, 0], euler[i, 1], euler[i, 2], out[i])


def rotation_matrices(euler: np.ndarray) -> np.ndarray:
    """(N, 3) roll, pitch, yaw -> (N, 3, 3) body-to-world rotations."""
    euler = np.ascontiguousarray(np.atleast_2d(euler), dtype=float)
    out = np.empty((euler.shape[0], 3, 3))
    _rotations(euler, out)
    return out


# WGS84 ellipsoid (NIMA TR8350.2)
WGS84_A = 6378137.0
WGS84_F = 1.0 / 298.257223563
WGS84_B = WGS84_A * (1.0 - WGS84_F)
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


@numba.njit(cache=True)
def _geodetic_to_ecef(lat, lon, h):
    sl, cl = math.sin(lat), math.cos(lat)
    n = WGS84_A / math.sqrt(1.0 - WGS84_E2 * sl * sl)
    return (n + h) * cl * math.cos(lon), (n + h) * cl * math.sin(lon), (n * (1.0 - WGS84_E2) + h) * sl


@numba.njit(cache=True)
def _ecef_to_geodetic(x, y, z):
    """Heikkinen's closed form (1982), as in Zhu, IEEE T-AES 30(3), 1994: sub-millimetre everywhere."""
    a, b, e2 = WGS84_A, WGS84_B, WGS84_E2
    ep2 = (a * a - b * b) / (b * b)
    p = math.sqrt(x * x + y * y)
    f = 54.0 * b * b * z * z
    g = p * p + (1.0 - e2) * z * z - e2 * (a * a - b * b)
    c = e2 * e2 * f * p * p / (g * g * g)
    s = (1.0 + c + math.sqrt(c * c + 2.0 * c)) ** (1.0 / 3.0)
    pp = f / (3.0 * (s + 1.0 / s + 1.0) ** 2 * g * g)
    q = math.sqrt(1.0 + 2.0 * e2 * e2 * pp)
    r0 = (-pp * e2 * p / (1.0 + q)
          + math.sqrt(max(0.5 * a * a * (1.0 + 1.0 / q) - pp * (1.0 - e2) * z * z / (q * (1.0 + q)) - 0.5 * pp * p * p, 0.0)))
    u = math.sqrt((p - e2 * r0) ** 2 + z * z)
    v = math.sqrt((p - e2 * r0) ** 2 + (1.0 - e2) * z * z)
    z0 = b * b * z / (a * v)
    h = u * (1.0 - b * b / (a * v))
    return math.atan2(z + ep2 * z0, p), math.atan2(y, x), h


@numba.njit(cache=True)
def _enu_to_geodetic(enu, lat0, lon0, h0, lat_out, lon_out, alt_out):
    x0, y0, z0 = _geodetic_to_ecef(lat0, lon0, h0)
    sp, cp, sl, cl = math.sin(lat0), math.cos(lat0), math.sin(lon0), math.cos(lon0)
    for i in range(enu.shape[0]):
        e, n, u = enu[i, 0], enu[i, 1], enu[i, 2]
        x = x0 - sl * e - sp * cl * n + cp * cl * u
        y = y0 + cl * e - sp * sl * n + cp * sl * u
        z = z0 + cp * n + sp * u
        lat, lon, h = _ecef_to_geodetic(x, y, z)
        lat_out[i] = math.degrees(lat)
        lon_out[i] = math.degrees(lon)
        alt_out[i] = h


@numba.njit(cache=True)
def _geodetic_to_enu(lat_deg, lon_deg, alt, lat0, lon0, h0, out):
    x0, y0, z0 = _geodetic_to_ecef(lat0, lon0, h0)
    sp, cp, sl, cl = math.sin(lat0), math.cos(lat0), math.sin(lon0), math.cos(lon0)
    for i in range(lat_deg.shape[0]):
        x, y, z = _geodetic_to_ecef(math.radians(lat_deg[i]), math.radians(lon_deg[i]), alt[i])
        dx, dy, dz = x - x0, y - y0, z - z0
        out[i, 0] = -sl * dx + cl * dy
        out[i, 1] = -sp * cl * dx - sp * sl * dy + cp * dz
        out[i, 2] = cp * cl * dx + cp * sl * dy + sp * dz


class GeodeticOrigin:
    """The scenario's WGS84 origin and the ENU tangent plane at it.

    The conversions are compiled (a vehicle converts its GNSS fix and its truth every step, where
    pymap3d's per-call overhead dominated); tests check them against pymap3d to 1e-9 deg and 0.1 mm.
    """

    def __init__(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        self.lat_deg = float(lat_deg)
        self.lon_deg = float(lon_deg)
        self.alt_m = float(alt_m)
        self._lat0 = math.radians(self.lat_deg)
        self._lon0 = math.radians(self.lon_deg)

    def enu_to_geodetic(self, enu: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, 3) ENU metres -> (lat_deg, lon_deg, alt_m) arrays of shape (N,), WGS84 ellipsoid height."""
        enu = np.ascontiguousarray(np.atleast_2d(enu), dtype=float)
        n = enu.shape[0]
        lat, lon, alt = np.empty(n), np.empty(n), np.empty(n)
        _enu_to_geodetic(enu, self._lat0, self._lon0, self.alt_m, lat, lon, alt)
        return lat, lon, alt

    def geodetic_to_enu(self, lat_deg, lon_deg, alt_m) -> np.ndarray:
        """WGS84 (lat_deg, lon_deg, alt_m) arrays -> (N, 3) ENU metres."""
        lat = np.ascontiguousarray(np.atleast_1d(lat_deg), dtype=float)
        lon = np.ascontiguousarray(np.atleast_1d(lon_deg), dtype=float)
        alt = np.ascontiguousarray(np.atleast_1d(alt_m), dtype=float)
        out = np.empty((lat.shape[0], 3))
        _geodetic_to_enu(lat, lon, alt, self._lat0, self._lon0, self.alt_m, out)
        return out


_SWAP_XY = np.array([1, 0, 2])  # (x, y, z) -> (y, x, z); the sign of z is flipped after


def enu_to_ned(v: np.ndarray) -> np.ndarray:
    """Swap an (..., 3) ENU vector to NED (for GNSS/MAVLink boundaries only): a new array."""
    out = np.asarray(v).take(_SWAP_XY, axis=-1)  # one copy, not np.stack's three (a GNSS fix converts twice)
    np.negative(out[..., 2], out=out[..., 2])
    return out


def ned_to_enu(v: np.ndarray) -> np.ndarray:
    """Swap an (..., 3) NED vector to ENU: a new array."""
    return enu_to_ned(v)

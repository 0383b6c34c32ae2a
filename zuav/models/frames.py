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
import pymap3d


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


class GeodeticOrigin:
    """The scenario's WGS84 origin and the ENU tangent plane at it (pymap3d does the geodesy)."""

    def __init__(self, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        self.lat_deg = float(lat_deg)
        self.lon_deg = float(lon_deg)
        self.alt_m = float(alt_m)

    def enu_to_geodetic(self, enu: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(N, 3) ENU metres -> (lat_deg, lon_deg, alt_m) arrays of shape (N,), WGS84 ellipsoid height."""
        enu = np.atleast_2d(enu)
        return pymap3d.enu2geodetic(enu[:, 0], enu[:, 1], enu[:, 2], self.lat_deg, self.lon_deg, self.alt_m)

    def geodetic_to_enu(self, lat_deg, lon_deg, alt_m) -> np.ndarray:
        """WGS84 (lat_deg, lon_deg, alt_m) arrays -> (N, 3) ENU metres."""
        e, n, u = pymap3d.geodetic2enu(lat_deg, lon_deg, alt_m, self.lat_deg, self.lon_deg, self.alt_m)
        return np.stack([np.atleast_1d(e), np.atleast_1d(n), np.atleast_1d(u)], axis=-1)


def enu_to_ned(v: np.ndarray) -> np.ndarray:
    """Swap an (..., 3) ENU vector to NED (for GNSS/MAVLink boundaries only)."""
    v = np.asarray(v)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def ned_to_enu(v: np.ndarray) -> np.ndarray:
    """Swap an (..., 3) NED vector to ENU."""
    v = np.asarray(v)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)

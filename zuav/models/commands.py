"""Checks a command must pass before the autopilot sees it (every input is hostile, DESIGN.md §2).

A command on the bus can be schema-valid and still absurd: a goto without a target, to 1e9 m, below
the ground. :func:`check_command` returns the reason to reject it, or None. ``land`` and ``rtl`` need
nothing and always pass: they are what brings a vehicle home.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Geofence:
    """PX4's geofence, relative to home. PX4 leaves GF_MAX_HOR_DIST / GF_MAX_VER_DIST at 0 (off); zuav
    sets finite defaults so no command flies a vehicle away. [D]"""

    max_horizontal_m: float = 1000.0  # like PX4 GF_MAX_HOR_DIST
    max_altitude_m: float = 120.0  # like PX4 GF_MAX_VER_DIST; 120 m AGL is the EU/US open-category ceiling
    min_altitude_m: float = 1.0  # [D] targets below this would fly into the ground
    max_waypoints: int = 500  # [D] mission size limit


MIN_SPEED_M_S = 0.5  # [D] slower legs take minutes
MAX_SPEED_M_S = 12.0  # m/s, PX4 MPC_XY_VEL_MAX default
MAX_CLIMB_M_S = 3.0  # m/s, PX4 MPC_Z_VEL_MAX_UP default (the autopilot caps descent at MPC_Z_VEL_MAX_DN, 1.5)


def _point_problem(p, home: np.ndarray, fence: Geofence, what: str) -> str | None:
    if p is None:
        return f"{what} is missing"
    a = np.asarray(p, float)
    if a.shape != (3,):
        return f"{what} must be [x, y, z] in metres ENU"
    if not np.all(np.isfinite(a)):
        return f"{what} {a.tolist()} is not finite"
    if math.hypot(a[0] - home[0], a[1] - home[1]) > fence.max_horizontal_m:
        return f"{what} {np.round(a, 1).tolist()} is beyond the geofence ({fence.max_horizontal_m:.0f} m from home)"
    if a[2] > fence.max_altitude_m:
        return f"{what} altitude {a[2]:.1f} m is above the geofence ({fence.max_altitude_m:.0f} m)"
    if a[2] < fence.min_altitude_m:
        return f"{what} altitude {a[2]:.1f} m is below the minimum ({fence.min_altitude_m:.0f} m)"
    return None


def check_command(kind: str, target, altitude, waypoints, home: np.ndarray, fence: Geofence,
                  speed: float | None = None, velocity=None) -> str | None:
    """The reason to reject a command, or None if the autopilot may take it."""
    if kind in ("land", "rtl", "hold", "arm", "disarm", "terminate"):
        return None
    if kind == "speed":
        if speed is None or not math.isfinite(speed) or not MIN_SPEED_M_S <= speed <= MAX_SPEED_M_S:
            return f"speed {speed} m/s must be within {MIN_SPEED_M_S}..{MAX_SPEED_M_S} m/s"
        return None
    if kind == "goto":
        return _point_problem(target, home, fence, "goto target")
    if kind == "velocity":
        if velocity is None:
            return "velocity is missing"
        v = np.asarray(velocity, float)
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            return "velocity must be [east, north, up] in m/s, finite"
        if math.hypot(v[0], v[1]) > MAX_SPEED_M_S or abs(v[2]) > MAX_CLIMB_M_S:
            return (f"velocity {np.round(v, 1).tolist()} m/s: at most {MAX_SPEED_M_S:.0f} m/s horizontally and "
                    f"{MAX_CLIMB_M_S:.0f} m/s vertically")
        return None
    if kind == "takeoff":
        if altitude is None:
            return None  # the vehicle's configured take-off altitude
        if not math.isfinite(altitude) or not fence.min_altitude_m <= altitude <= fence.max_altitude_m:
            return (f"takeoff altitude {altitude} m must be within {fence.min_altitude_m:.0f}.."
                    f"{fence.max_altitude_m:.0f} m")
        return None
    if kind == "mission":
        if waypoints is None:
            return None  # fly the mission the vehicle already has
        if len(waypoints) == 0:
            return "mission has no waypoints"
        if len(waypoints) > fence.max_waypoints:
            return f"mission has {len(waypoints)} waypoints; at most {fence.max_waypoints}"
        for j, wp in enumerate(waypoints):
            problem = _point_problem(wp, home, fence, f"waypoint {j}")
            if problem:
                return problem
        return None
    return f"unknown command {kind!r}"

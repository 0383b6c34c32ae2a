"""Downward rangefinder and downward optical flow over the ground at z = 0 and whatever stands on it.

Both look along the body's -z axis: with obstacles in the scene (``scene``, zuav.models.scene) the ray
ends on the first thing it meets, a roof or a sphere below the vehicle as well as the ground, so a
drone crossing a building reads the roof (and its EKF, fusing that range as height, is misled as a
real one is without a terrain estimator).

Optical attacks reach the flow sensor's camera (Davidson et al., "Controlling UAVs with sensor input
spoofing attacks", WOOT 2016; ../shared/reference/attacks-remoteid.md): a pattern moving on the ground
at v_p makes the sensor measure the vehicle's velocity *relative to the pattern*, (v - v_p) / h; a
laser dazzles it (no features, quality 0) above an irradiance threshold.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from zuav.models.effects import Effects, FaultState
from zuav.models.noise import NoiseBank
from zuav.models.scene import ray_down
from zuav.models.sensors.base import Truth


@numba.njit(cache=True)
def _level_distance(height, rot, noise, sigma, out):
    """(N,) height over the level ground seen along the body -z axis (cos tilt floored at 1e-3), plus
    noise * sigma: down_distance over the plane, with the sensor's noise, one vehicle at a time."""
    for v in range(height.shape[0]):
        c = rot[v, 2, 2]
        out[v] = height[v] / (c if c > 1e-3 else 1e-3) + noise[v] * sigma
    return out


def _sees_plane_only(scene) -> bool:
    return scene is None or (not len(scene) and scene.terrain.flat)


def down_distance(scene, truth: Truth, cos_tilt: np.ndarray) -> np.ndarray:
    """(N,) true distance along the body -z axis: to the ground plane, or the first obstacle with a scene."""
    height = truth.pos_enu[:, 2] if scene is None or scene.terrain.flat else \
        truth.pos_enu[:, 2] - scene.terrain.heights(truth.pos_enu)
    flat = height / np.where(cos_tilt > 1e-3, cos_tilt, 1e-3)  # the level ground under it, seen tilted
    if scene is None or (not len(scene) and scene.terrain.flat):
        return flat
    hit = ray_down(scene, truth.t, truth.pos_enu, truth.rotation, 1e4)
    return np.where(np.isfinite(hit), hit, flat)


@dataclass(frozen=True)
class RangefinderParams:
    rate_hz: float = 50.0  # Benewake TFmini Plus runs at 1-1000 Hz (datasheet); 50 Hz is enough here
    min_m: float = 0.1  # TFmini Plus datasheet operating range 0.1-12 m
    max_m: float = 12.0
    noise_m: float = 0.02  # TFmini Plus accuracy +-5 cm below 6 m (datasheet), taken as ~2.5 sigma
    max_tilt_cos: float = 0.866  # beyond 30 deg of tilt the spot leaves the flat-ground assumption
    fov_deg: float = 3.6  # TFmini Plus datasheet: 3.6 deg field of view (what its receiver takes light from)

    @staticmethod
    def ideal() -> "RangefinderParams":
        return RangefinderParams(noise_m=0.0)


@dataclass
class RangeReading:
    distance_m: np.ndarray  # (N,) along the body -z axis
    valid: np.ndarray  # (N,) inside the sensor's range and tilt limits (and delivered)
    present: np.ndarray  # (N,) bool


class Rangefinder:
    name = "range"

    def __init__(self, params: RangefinderParams, noise: NoiseBank, faults: FaultState) -> None:
        self.params = params
        self.rate_hz = params.rate_hz
        self.noise = noise  # dim 1
        self.faults = faults
        self.scene = None  # zuav.models.scene.Obstacles: set by the stack when the scenario has obstacles

    def _sees_spoofer(self, truth: Truth, effects: Effects) -> np.ndarray:
        """(N,) the spoofer's lit ground disc overlaps the footprint of the receiver's field of view: the beam's
        axis meets the disc's plane within the disc's radius plus the footprint's (h tan(fov / 2))."""
        src = effects.range_spoof_from_enu
        have = np.isfinite(src[:, 0])
        axis = -truth.rotation[:, :, 2]  # the body's -z in ENU
        below = axis[:, 2] < -0.1  # looking down at all
        h = truth.pos_enu[:, 2] - np.where(have, src[:, 2], 0.0)
        s = np.where(below, h / np.where(below, -axis[:, 2], 1.0), 0.0)  # along the axis to the disc's plane
        hit = truth.pos_enu[:, 0:2] + s[:, None] * axis[:, 0:2]
        off = np.hypot(hit[:, 0] - np.where(have, src[:, 0], 0.0), hit[:, 1] - np.where(have, src[:, 1], 0.0))
        footprint = s * np.tan(np.radians(0.5 * self.params.fov_deg))
        return have & below & (s > 0.0) & (off <= effects.range_spoof_radius_m + footprint)

    def measure(self, truth: Truth, effects: Effects) -> RangeReading:
        """Distance along the body -z axis to the ground plane or an obstacle."""
        p = self.params
        cos_tilt = truth.rotation[:, 2, 2]
        w = self.noise.draw()[:, 0]
        if _sees_plane_only(self.scene):
            distance = _level_distance(truth.pos_enu[:, 2], truth.rotation, w, p.noise_m, np.empty(w.shape[0]))
        else:
            distance = down_distance(self.scene, truth, cos_tilt) + w * p.noise_m
        if effects.range_spoofed:  # pulses lit inside its field of view's footprint move the distance it reports
            distance = np.where(self._sees_spoofer(truth, effects),
                                np.maximum(distance + effects.range_spoof_offset_m, 0.0), distance)
        present = np.ones(distance.shape[0], dtype=bool)
        fault = effects.fault("range")
        if fault is not None or self.faults.tracking:
            values, present = self.faults.apply(fault, distance[:, None], present)
            distance = values[:, 0]
        valid = _in_limits(cos_tilt, distance, present, p.max_tilt_cos, p.min_m, p.max_m, np.empty(present.shape[0],
                                                                                                   dtype=np.bool_))
        return RangeReading(distance, valid, present)


@dataclass(frozen=True)
class FlowParams:
    rate_hz: float = 50.0  # PMW3901 modules report at >100 Hz; fused at 50 Hz
    min_distance_m: float = 0.08  # PMW3901 datasheet: working range from 80 mm
    max_distance_m: float = 20.0  # [D] texture resolution limit assumed for outdoor flight
    noise_rad_s: float = 0.05  # [D] per axis, below PX4's assumed EKF2_OF_N_MIN = 0.15 rad/s
    dazzle_irradiance_w_m2: float = 240.0  # [D] 10,000 lux of 660 nm light (V = 0.061, 41.7 lm/W), the level that
    #   collapsed camera features in the laser-blinding study the reference cites (IEEE 9444889)

    @staticmethod
    def ideal() -> "FlowParams":
        return FlowParams(noise_rad_s=0.0)


@dataclass
class FlowReading:
    flow_rad_s: np.ndarray  # (N, 2) body x/y
    distance_m: np.ndarray  # (N,) the sensor's own distance to the ground
    quality: np.ndarray  # (N,) 0-255
    present: np.ndarray  # (N,) bool


@numba.njit(cache=True)
def _in_limits(cos_tilt, distance, present, max_tilt_cos, min_m, max_m, out):
    """The rangefinder's valid readings: tilt within its limit, distance in range, delivered."""
    for v in range(out.shape[0]):
        out[v] = cos_tilt[v] > max_tilt_cos and distance[v] >= min_m and distance[v] <= max_m and present[v]
    return out


@numba.njit(cache=True)
def _quality(valid, present, out):
    """The flow's quality: 255 where valid and delivered, else 0."""
    for v in range(out.shape[0]):
        out[v] = 255 if valid[v] and present[v] else 0
    return out


@numba.njit(cache=True)
def _flow(rot, vel, distance, dazzled, noise, sigma, min_d, max_d, flow, valid):
    """OpticalFlow.measure per vehicle: the body-frame velocity (R^T v)_xy over the distance where the
    reading is valid (tilt within acos 0.7, distance in range, not dazzled; else over 1 m), plus noise."""
    for v in range(rot.shape[0]):
        d = distance[v]
        ok = rot[v, 2, 2] > 0.7 and d >= min_d and d <= max_d and not dazzled[v]
        valid[v] = ok
        safe = d if ok else 1.0
        for a in range(2):
            v_body = rot[v, 0, a] * vel[v, 0] + rot[v, 1, a] * vel[v, 1] + rot[v, 2, a] * vel[v, 2]
            flow[v, a] = v_body / safe + noise[v, a] * sigma


class OpticalFlow:
    """Rotation-compensated translational flow: body-frame horizontal velocity over distance [rad/s]."""

    name = "flow"

    def __init__(self, params: FlowParams, noise: NoiseBank, faults: FaultState) -> None:
        self.params = params
        self.rate_hz = params.rate_hz
        self.noise = noise  # dim 2
        self.faults = faults
        self.scene = None  # as the rangefinder's
        self._zero_buf = np.zeros(0)

    def _zeros(self, n: int) -> np.ndarray:
        if self._zero_buf.shape[0] != n:
            self._zero_buf = np.zeros(n)
        return self._zero_buf

    def measure(self, truth: Truth, effects: Effects) -> FlowReading:
        p = self.params
        rotations = truth.rotation
        cos_tilt = rotations[:, 2, 2]
        n = cos_tilt.shape[0]
        if _sees_plane_only(self.scene):
            distance = _level_distance(truth.pos_enu[:, 2], rotations, self._zeros(n), 0.0, np.empty(n))  # no noise
        else:
            distance = down_distance(self.scene, truth, cos_tilt)
        vel = truth.vel_enu
        dazzled = np.zeros(n, dtype=bool)
        if effects.optical:
            vel = vel - effects.flow_pattern_vel_enu
            dazzled = ~(effects.flow_laser_irradiance_w_m2 < p.dazzle_irradiance_w_m2)  # NaN: dazzled, as before
        flow, valid = np.empty((n, 2)), np.empty(n, dtype=np.bool_)
        _flow(rotations, vel, distance, dazzled, self.noise.draw(), p.noise_rad_s, p.min_distance_m, p.max_distance_m,
              flow, valid)
        present = np.ones(distance.shape[0], dtype=bool)
        fault = effects.fault("flow")
        if fault is not None or self.faults.tracking:
            flow, present = self.faults.apply(fault, flow, present)
        quality = _quality(valid, present, np.empty(n, dtype=np.int64))
        return FlowReading(flow, distance, quality, present)

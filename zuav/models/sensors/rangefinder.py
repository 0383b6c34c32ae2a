"""Downward rangefinder and downward optical flow over flat ground at z = 0."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zuav.models.noise import NoiseBank


@dataclass(frozen=True)
class RangefinderParams:
    rate_hz: float = 50.0  # Benewake TFmini Plus runs at 1-1000 Hz (datasheet); 50 Hz is enough here
    min_m: float = 0.1  # TFmini Plus datasheet operating range 0.1-12 m
    max_m: float = 12.0
    noise_m: float = 0.02  # TFmini Plus accuracy +-5 cm below 6 m (datasheet), taken as ~2.5 sigma
    max_tilt_cos: float = 0.866  # beyond 30 deg of tilt the spot leaves the flat-ground assumption

    @staticmethod
    def ideal() -> "RangefinderParams":
        return RangefinderParams(noise_m=0.0)


class Rangefinder:
    def __init__(self, params: RangefinderParams, noise: NoiseBank) -> None:
        self.params = params
        self.noise = noise  # dim 1

    def measure(self, z: np.ndarray, rotations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(distance_m, valid) along the body -z axis to the ground plane."""
        p = self.params
        cos_tilt = rotations[:, 2, 2]
        safe = np.where(cos_tilt > 1e-3, cos_tilt, 1e-3)
        distance = z / safe + self.noise.draw()[:, 0] * p.noise_m
        valid = (cos_tilt > p.max_tilt_cos) & (distance >= p.min_m) & (distance <= p.max_m)
        return distance, valid


@dataclass(frozen=True)
class FlowParams:
    rate_hz: float = 50.0  # PMW3901 modules report at >100 Hz; fused at 50 Hz
    min_distance_m: float = 0.08  # PMW3901 datasheet: working range from 80 mm
    max_distance_m: float = 20.0  # [D] texture resolution limit assumed for outdoor flight
    noise_rad_s: float = 0.05  # [D] per axis, below PX4's assumed EKF2_OF_N_MIN = 0.15 rad/s

    @staticmethod
    def ideal() -> "FlowParams":
        return FlowParams(noise_rad_s=0.0)


class OpticalFlow:
    """Rotation-compensated translational flow: body-frame horizontal velocity over distance [rad/s]."""

    def __init__(self, params: FlowParams, noise: NoiseBank) -> None:
        self.params = params
        self.noise = noise  # dim 2

    def measure(self, z: np.ndarray, vel_enu: np.ndarray, rotations: np.ndarray):
        """(flow_rad_s (N, 2), distance_m (N,), quality (N,) 0-255)."""
        p = self.params
        cos_tilt = rotations[:, 2, 2]
        distance = z / np.where(cos_tilt > 1e-3, cos_tilt, 1e-3)
        v_body = np.einsum("nji,nj->ni", rotations, vel_enu)
        valid = (cos_tilt > 0.7) & (distance >= p.min_distance_m) & (distance <= p.max_distance_m)
        safe = np.where(valid, distance, 1.0)
        flow = v_body[:, 0:2] / safe[:, None] + self.noise.draw() * p.noise_rad_s
        quality = np.where(valid, 255, 0).astype(np.int64)
        return flow, distance, quality

"""Three-axis magnetometer: the Earth's field at the origin, rotated into the body frame."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from zuav.models.effects import Effects, FaultState
from zuav.models.noise import NoiseBank
from zuav.models.sensors.base import Truth


@dataclass(frozen=True)
class MagParams:
    rate_hz: float = 50.0  # LIS3MDL runs up to 80 Hz in ultra-high-performance mode (ST datasheet)
    # white noise per axis, PX4 sensor_mag_sim: 0.02, 0.02, 0.03 gauss (x, y, z)
    noise_t: tuple[float, float, float] = (2.0e-6, 2.0e-6, 3.0e-6)

    @staticmethod
    def ideal() -> "MagParams":
        return MagParams(noise_t=(0.0, 0.0, 0.0))


def earth_field_enu(declination_deg: float, inclination_deg: float, intensity_t: float) -> np.ndarray:
    """Earth field vector in ENU [T] from declination (east of north), inclination (down) and intensity."""
    d = math.radians(declination_deg)
    i = math.radians(inclination_deg)
    h = intensity_t * math.cos(i)
    return np.array([h * math.sin(d), h * math.cos(d), -intensity_t * math.sin(i)])


@dataclass
class MagReading:
    field_flu: np.ndarray  # (N, 3) tesla
    present: np.ndarray  # (N,) bool


class Magnetometer:
    name = "mag"

    def __init__(self, params: MagParams, noise: NoiseBank, field_enu: np.ndarray, faults: FaultState) -> None:
        self.params = params
        self.rate_hz = params.rate_hz
        self.noise = noise  # dim 3
        self.field_enu = field_enu
        self.faults = faults

    def measure(self, truth: Truth, effects: Effects) -> MagReading:
        """Body-frame field [T] (N, 3) for the body-to-world rotations."""
        body = np.einsum("nji,j->ni", truth.rotation, self.field_enu)
        if effects.magnetic:  # a coil's field adds to the Earth's where the sensor is
            body = body + np.einsum("nji,nj->ni", truth.rotation, effects.mag_field_enu_t)
        field_flu = body + self.noise.draw() * np.asarray(self.params.noise_t)
        present = np.ones(body.shape[0], dtype=bool)
        fault = effects.fault("mag")
        if fault is not None or self.faults.tracking:
            field_flu, present = self.faults.apply(fault, field_flu, present)
        return MagReading(field_flu, present)

"""Three-axis magnetometer: the Earth's field at the origin, rotated into the body frame."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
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


@numba.njit(cache=True)
def _body_field(rot, earth, coil, magnetic, noise, sigma, out):
    """Magnetometer.measure per vehicle: R^T m of the Earth's field, plus R^T of a coil's field at the
    sensor (magnetic), plus noise * sigma per axis."""
    for v in range(rot.shape[0]):
        for i in range(3):
            b = rot[v, 0, i] * earth[0] + rot[v, 1, i] * earth[1] + rot[v, 2, i] * earth[2]
            if magnetic:
                b = b + (rot[v, 0, i] * coil[v, 0] + rot[v, 1, i] * coil[v, 1] + rot[v, 2, i] * coil[v, 2])
            out[v, i] = b + noise[v, i] * sigma[i]
    return out


class Magnetometer:
    name = "mag"

    def __init__(self, params: MagParams, noise: NoiseBank, field_enu: np.ndarray, faults: FaultState) -> None:
        self.params = params
        self.rate_hz = params.rate_hz
        self.noise = noise  # dim 3
        self.field_enu = field_enu
        self.faults = faults
        self._sigma: tuple | None = None  # (params, field_enu, and those as arrays)

    def measure(self, truth: Truth, effects: Effects) -> MagReading:
        """Body-frame field [T] (N, 3) for the body-to-world rotations."""
        rot = truth.rotation
        n = rot.shape[0]
        if self._sigma is None or self._sigma[0] is not self.params or self._sigma[1] is not self.field_enu:
            self._sigma = (self.params, self.field_enu, np.asarray(self.params.noise_t, float),
                           np.asarray(self.field_enu, float))
        _, _, sigma, earth = self._sigma
        # a coil's field adds to the Earth's where the sensor is
        coil = effects.mag_field_enu_t if effects.magnetic else earth[None, :]
        field_flu = _body_field(rot, earth, coil, effects.magnetic, self.noise.draw(), sigma, np.empty((n, 3)))
        present = np.ones(n, dtype=bool)
        fault = effects.fault("mag")
        if fault is not None or self.faults.tracking:
            field_flu, present = self.faults.apply(fault, field_flu, present)
        return MagReading(field_flu, present)

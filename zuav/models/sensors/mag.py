"""Three-axis magnetometer: the Earth's field at the origin, rotated into the body frame."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from zuav.models.noise import NoiseBank


@dataclass(frozen=True)
class MagParams:
    rate_hz: float = 50.0  # LIS3MDL runs up to 80 Hz in ultra-high-performance mode (ST datasheet)
    noise_t: float = 3.2e-7  # tesla RMS (3.2 mgauss, LIS3MDL datasheet, +-4 gauss, X/Y axes)

    @staticmethod
    def ideal() -> "MagParams":
        return MagParams(noise_t=0.0)


def earth_field_enu(declination_deg: float, inclination_deg: float, intensity_t: float) -> np.ndarray:
    """Earth field vector in ENU [T] from declination (east of north), inclination (down) and intensity."""
    d = math.radians(declination_deg)
    i = math.radians(inclination_deg)
    h = intensity_t * math.cos(i)
    return np.array([h * math.sin(d), h * math.cos(d), -intensity_t * math.sin(i)])


class Magnetometer:
    def __init__(self, params: MagParams, noise: NoiseBank, field_enu: np.ndarray) -> None:
        self.params = params
        self.noise = noise  # dim 3
        self.field_enu = field_enu

    def measure(self, rotations: np.ndarray) -> np.ndarray:
        """Body-frame field [T] (N, 3) for body-to-world rotations (N, 3, 3)."""
        body = np.einsum("nji,j->ni", rotations, self.field_enu)
        return body + self.noise.draw() * self.params.noise_t

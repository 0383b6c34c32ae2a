"""Barometer over the ICAO standard atmosphere (ISO 2533), troposphere layer."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zuav.models.noise import NoiseBank

# ISO 2533 / ICAO standard atmosphere sea-level values and troposphere lapse rate
P0_PA = 101325.0
T0_K = 288.15
LAPSE_K_PER_M = 0.0065
# exponent g0 M / (R L) with g0 = 9.80665, M = 0.0289644 kg/mol, R = 8.31446 J/(mol K)
ISA_EXPONENT = 9.80665 * 0.0289644 / (8.31446 * LAPSE_K_PER_M)


def isa_pressure(alt_msl_m: np.ndarray) -> np.ndarray:
    """Static pressure [Pa] at a geopotential altitude above mean sea level [m]."""
    return P0_PA * (1.0 - LAPSE_K_PER_M * alt_msl_m / T0_K) ** ISA_EXPONENT


def isa_altitude(pressure_pa: np.ndarray) -> np.ndarray:
    """Pressure altitude [m] for a static pressure [Pa] (inverse of :func:`isa_pressure`)."""
    return T0_K / LAPSE_K_PER_M * (1.0 - (pressure_pa / P0_PA) ** (1.0 / ISA_EXPONENT))


@dataclass(frozen=True)
class BaroParams:
    rate_hz: float = 50.0  # a common MS5611 setting (OSR 4096 conversion takes 9.04 ms, MS5611 datasheet)
    pressure_noise_pa: float = 1.2  # Pa RMS, MS5611 datasheet resolution at OSR 4096 (0.012 mbar), ~0.1 m

    @staticmethod
    def ideal() -> "BaroParams":
        return BaroParams(pressure_noise_pa=0.0)


class Barometer:
    def __init__(self, params: BaroParams, noise: NoiseBank, origin_alt_m: float) -> None:
        self.params = params
        self.noise = noise  # dim 1
        self.origin_alt_m = origin_alt_m

    def measure(self, z_enu: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(pressure_pa, temperature_k, pressure altitude m) for vehicle heights z above the origin."""
        alt = self.origin_alt_m + z_enu
        pressure = isa_pressure(alt) + self.noise.draw()[:, 0] * self.params.pressure_noise_pa
        temperature = T0_K - LAPSE_K_PER_M * alt
        return pressure, temperature, isa_altitude(pressure)

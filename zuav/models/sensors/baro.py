"""Barometer over the ICAO standard atmosphere (ISO 2533), troposphere layer."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zuav.models.effects import Effects, FaultState
from zuav.models.noise import NoiseBank
from zuav.models.sensors.base import Truth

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


@dataclass
class BaroReading:
    pressure_pa: np.ndarray  # (N,)
    temperature_k: np.ndarray  # (N,)
    pressure_alt_m: np.ndarray  # (N,) ISA pressure altitude
    present: np.ndarray  # (N,) bool


class Barometer:
    name = "baro"

    def __init__(self, params: BaroParams, noise: NoiseBank, origin_alt_m: float, faults: FaultState) -> None:
        self.params = params
        self.rate_hz = params.rate_hz
        self.noise = noise  # dim 1
        self.origin_alt_m = origin_alt_m
        self.faults = faults

    def measure(self, truth: Truth, effects: Effects) -> BaroReading:
        """Pressure, temperature and pressure altitude for vehicle heights z above the origin."""
        alt = self.origin_alt_m + truth.pos_enu[:, 2]
        pressure = isa_pressure(alt) + self.noise.draw()[:, 0] * self.params.pressure_noise_pa
        present = np.ones(alt.shape[0], dtype=bool)
        fault = effects.fault("baro")
        if fault is not None or self.faults.tracking:
            values, present = self.faults.apply(fault, pressure[:, None], present)
            pressure = values[:, 0]
        temperature = T0_K - LAPSE_K_PER_M * alt
        return BaroReading(pressure, temperature, isa_altitude(pressure), present)

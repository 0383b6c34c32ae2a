"""Barometer over the ICAO standard atmosphere (ISO 2533), troposphere layer."""

from __future__ import annotations

from dataclasses import dataclass

import numba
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


@numba.njit(cache=True)
def _sample(z, origin_alt, offset, noise, sigma, pressure, temperature):
    """Barometer.measure per vehicle: the ISA pressure at the vehicle's altitude plus its offset and
    noise, and the temperature there (isa_pressure, one vehicle at a time)."""
    for v in range(z.shape[0]):
        alt = origin_alt + z[v]
        pressure[v] = P0_PA * (1.0 - LAPSE_K_PER_M * alt / T0_K) ** ISA_EXPONENT + offset[v] + noise[v] * sigma
        temperature[v] = T0_K - LAPSE_K_PER_M * alt


@numba.njit(cache=True)
def _altitude(pressure, out):
    """isa_altitude, one vehicle at a time."""
    for v in range(pressure.shape[0]):
        out[v] = T0_K / LAPSE_K_PER_M * (1.0 - (pressure[v] / P0_PA) ** (1.0 / ISA_EXPONENT))
    return out


@dataclass(frozen=True)
class BaroParams:
    rate_hz: float = 50.0  # a common MS5611 setting (OSR 4096 conversion takes 9.04 ms, MS5611 datasheet)
    pressure_noise_pa: float = 1.2  # Pa RMS, MS5611 datasheet resolution at OSR 4096 (0.012 mbar), ~0.1 m
    # A fixed offset from the sensor's absolute error, drawn per vehicle at power-on: MS5611 datasheet
    # absolute accuracy +-1.5 mbar at 25 C, taken as 3 sigma (PX4 sensor_baro_sim: SIM_BARO_OFF_P, 0 by default)
    offset_sigma_pa: float = 150.0 / 3.0
    # Drift of that offset as a random walk; PX4's sensor_baro_sim hard-codes 0 Pa/s, and the MS5611's
    # long-term stability (1 mbar a year) is nothing over a flight, so 0 by default
    drift_pa_per_sqrt_s: float = 0.0

    @staticmethod
    def ideal() -> "BaroParams":
        return BaroParams(pressure_noise_pa=0.0, offset_sigma_pa=0.0)


@dataclass
class BaroReading:
    pressure_pa: np.ndarray  # (N,)
    temperature_k: np.ndarray  # (N,)
    pressure_alt_m: np.ndarray  # (N,) ISA pressure altitude
    present: np.ndarray  # (N,) bool


class Barometer:
    name = "baro"

    def __init__(self, params: BaroParams, noise: NoiseBank, origin_alt_m: float, faults: FaultState,
                 turn_on: np.ndarray | None = None) -> None:
        self.params = params
        # turn_on (N, 2): standard normals drawn once per vehicle (offset, drift stream seed)
        n_turn_on = turn_on if turn_on is not None else np.zeros((1, 2))
        self.offset_pa = n_turn_on[:, 0] * params.offset_sigma_pa
        self.rate_hz = params.rate_hz
        self.noise = noise  # dim 1
        self.origin_alt_m = origin_alt_m
        self.faults = faults

    def measure(self, truth: Truth, effects: Effects) -> BaroReading:
        """Pressure, temperature and pressure altitude for vehicle heights z above the origin."""
        z = truth.pos_enu[:, 2]
        n = z.shape[0]
        w = self.noise.draw()
        p = self.params
        if p.drift_pa_per_sqrt_s:
            self.offset_pa = self.offset_pa + w[:, 1] * p.drift_pa_per_sqrt_s * (1.0 / p.rate_hz) ** 0.5
        pressure, temperature = np.empty(n), np.empty(n)
        offset = np.asarray(self.offset_pa, float)
        if offset.shape != (n,):  # one offset for every vehicle (built without turn-on draws)
            offset = np.broadcast_to(offset, (n,)).copy()
        _sample(z, float(self.origin_alt_m), offset, w[:, 0], p.pressure_noise_pa, pressure, temperature)
        present = np.ones(n, dtype=bool)
        fault = effects.fault("baro")
        if fault is not None or self.faults.tracking:
            values, present = self.faults.apply(fault, pressure[:, None], present)
            pressure = np.ascontiguousarray(values[:, 0], dtype=float)
        return BaroReading(pressure, temperature, _altitude(pressure, np.empty(n)), present)

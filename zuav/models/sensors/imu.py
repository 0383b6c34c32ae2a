"""IMU: 3-axis gyroscope and accelerometer (specific force), body FLU.

Model per axis: y = clip(x + b + sigma_d * n, -range, range), with a bias b that starts at a turn-on
value and then random-walks, b += sigma_rw * sqrt(dt) * n. The discrete white-noise sigma is the noise
density times sqrt(sample rate). Defaults are those PX4's Gazebo IMU plugin takes from the ADIS16448
datasheet (PX4-SITL_gazebo gazebo_imu_plugin.h, kDefaultAdis*).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from zuav.models.noise import NoiseBank


@numba.njit(cache=True)
def _sample(rates, force, noise, gyro_bias, accel_bias, g_sigma, a_sigma, g_walk, a_walk, g_range, a_range,
            gyro, accel):
    for v in range(rates.shape[0]):
        for i in range(3):
            gyro_bias[v, i] += noise[v, 6 + i] * g_walk
            accel_bias[v, i] += noise[v, 9 + i] * a_walk
            g = rates[v, i] + gyro_bias[v, i] + noise[v, i] * g_sigma
            a = force[v, i] + accel_bias[v, i] + noise[v, 3 + i] * a_sigma
            gyro[v, i] = min(max(g, -g_range), g_range)
            accel[v, i] = min(max(a, -a_range), a_range)


@dataclass(frozen=True)
class ImuParams:
    gyro_noise_density: float = 2.0 * 35.0 / 3600.0 / 180.0 * math.pi  # rad/s/sqrt(Hz), ADIS16448 via PX4 SITL
    gyro_random_walk: float = 2.0 * 4.2 / 3600.0 / 180.0 * math.pi  # rad/s^2/sqrt(Hz), ADIS16448 via PX4 SITL
    gyro_turn_on_bias_sigma: float = 0.5 / 180.0 * math.pi  # rad/s, ADIS16448 via PX4 SITL
    accel_noise_density: float = 2.0 * 2.0e-3  # m/s^2/sqrt(Hz), ADIS16448 via PX4 SITL
    accel_random_walk: float = 2.0 * 3.0e-3  # m/s^3/sqrt(Hz), ADIS16448 via PX4 SITL
    accel_turn_on_bias_sigma: float = 20.0e-3 * 9.8  # m/s^2, ADIS16448 via PX4 SITL
    gyro_range: float = 1000.0 / 180.0 * math.pi  # rad/s, ADIS16448 datasheet (+-1000 deg/s)
    accel_range: float = 18.0 * 9.80665  # m/s^2, ADIS16448 datasheet (+-18 g)

    @staticmethod
    def ideal() -> "ImuParams":
        return ImuParams(0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


class Imu:
    """Gyro and accelerometer of N vehicles, sampled every physics step."""

    def __init__(self, params: ImuParams, noise: NoiseBank, turn_on: np.ndarray) -> None:
        self.params = params
        self.noise = noise  # dim 12: gyro white, accel white, gyro walk, accel walk
        n = turn_on.shape[0]
        self.gyro_bias = turn_on[:, 0:3] * params.gyro_turn_on_bias_sigma
        self.accel_bias = turn_on[:, 3:6] * params.accel_turn_on_bias_sigma
        self.gyro = np.zeros((n, 3))
        self.accel = np.zeros((n, 3))

    def measure(self, body_rates: np.ndarray, specific_force: np.ndarray, dt: float) -> None:
        """Sample the IMU over a step of dt seconds; results in ``self.gyro`` and ``self.accel``."""
        p = self.params
        rate_sqrt = math.sqrt(1.0 / dt)
        dt_sqrt = math.sqrt(dt)
        _sample(body_rates, specific_force, self.noise.draw(), self.gyro_bias, self.accel_bias,
                p.gyro_noise_density * rate_sqrt, p.accel_noise_density * rate_sqrt, p.gyro_random_walk * dt_sqrt,
                p.accel_random_walk * dt_sqrt, p.gyro_range, p.accel_range, self.gyro, self.accel)

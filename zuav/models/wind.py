"""Wind: a steady mean wind plus Dryden turbulence (MIL-F-8785C low-altitude model, in the
MIL-HDBK-1797 discrete form JSBSim implements as ``ttMilspec``), per vehicle.

Below 1000 ft, with h the height in metres (clipped at 10 ft as JSBSim does) and W20 the wind speed at
20 ft (../shared/reference/wind-contact-ekf.md §1.2, JSBSim FGWinds.cpp citing MIL-F-8785C Figs. 10-11):

    L_u = L_v = h / (0.177 + 0.002700 h)^1.2 ,  L_w = h            (8785C scale lengths)
    sigma_w = 0.1 W20 ,  sigma_u = sigma_v = sigma_w / (0.177 + 0.002700 h)^0.4

MIL-HDBK-1797 halves the v and w scale lengths (2 L_v = L_u, 2 L_w = h) and discretises the forming
filters for a step T << tau = L / V as (Yeager, NASA CR-1998-206937, eqs. 30-35):

    u_k = (1 - T/tau_u) u_{k-1} + sigma_u sqrt(2T/tau_u) n_k
    v_k = (1 - 2T/tau_v) v_{k-1} + sigma_v sqrt(4T/tau_v) n_k      (and w alike)

with V the airspeed (frozen-turbulence hypothesis), floored so that a hovering vehicle in calm air still
sees slowly varying gusts. u is along the mean wind, v across it, w vertical. Each vehicle draws from
its own stream.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zuav.models.noise import NoiseBank

FT = 0.3048
# W20 of the named intensities (JSBSim FGWinds.h, citing MIL-F-8785C Figs. 7 and 9): 15, 30, 45 kt
TURBULENCE_W20_M_S = {"none": 0.0, "light": 7.7, "moderate": 15.4, "severe": 23.1}


@dataclass(frozen=True)
class DrydenParams:
    w20_m_s: float = 0.0  # wind speed at 20 ft that sets the intensity
    min_height_m: float = 10.0 * FT  # JSBSim clips h at 10 ft
    min_airspeed_m_s: float = 1.0  # [D] floor on V in tau = L / V (JSBSim zeroes turbulence at V = 0)


def scales(h: np.ndarray, w20: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(L_u, L_w, sigma_u, sigma_w) of the 8785C low-altitude model at heights h [m]."""
    k = 0.177 + 0.002700 * h
    l_u = h / k ** 1.2
    sigma_w = 0.1 * w20 * np.ones_like(h)
    return l_u, h, sigma_w / k ** 0.4, sigma_w


class DrydenTurbulence:
    """Gust velocities (N, 3) ENU added to the mean wind, advanced every physics step."""

    def __init__(self, params: DrydenParams, noise: NoiseBank, mean_wind: np.ndarray) -> None:
        self.params = params
        self.noise = noise  # dim 3: u, v, w
        n = mean_wind.shape[0]
        self.mean = mean_wind
        self.uvw = np.zeros((n, 3))
        horiz = np.hypot(mean_wind[:, 0], mean_wind[:, 1])
        self.along = np.where(horiz[:, None] > 1e-6, np.stack([mean_wind[:, 0], mean_wind[:, 1], 0 * horiz], 1)
                              / np.maximum(horiz, 1e-6)[:, None], np.array([1.0, 0.0, 0.0]))
        self.across = np.stack([-self.along[:, 1], self.along[:, 0], 0 * horiz], axis=1)
        self.gust = np.zeros((n, 3))
        self._started = False

    @property
    def active(self) -> bool:
        return self.params.w20_m_s > 0.0

    def step(self, height: np.ndarray, vel_enu: np.ndarray, dt: float) -> np.ndarray:
        """Advance by dt for vehicles at heights [m] moving at vel_enu; returns the gust (N, 3) ENU."""
        p = self.params
        h = np.maximum(height, p.min_height_m)
        l_u, l_w, s_u, s_w = scales(h, p.w20_m_s)
        airspeed = np.maximum(np.linalg.norm(vel_enu - self.mean - self.gust, axis=1), p.min_airspeed_m_s)
        tau_u = l_u / airspeed
        tau_v = 0.5 * l_u / airspeed  # MIL-HDBK-1797: 2 L_v = L_u
        tau_w = 0.5 * l_w / airspeed  # 2 L_w = h
        n = self.noise.draw()
        if not self._started:  # start from the stationary distribution, not from calm
            self.uvw = n * np.stack([s_u, s_u, s_w], axis=1)
            self._started = True
        else:
            a_u = np.minimum(dt / tau_u, 1.0)
            a_v = np.minimum(2.0 * dt / tau_v, 1.0)
            a_w = np.minimum(2.0 * dt / tau_w, 1.0)
            self.uvw[:, 0] = (1.0 - a_u) * self.uvw[:, 0] + s_u * np.sqrt(2.0 * a_u) * n[:, 0]
            self.uvw[:, 1] = (1.0 - a_v) * self.uvw[:, 1] + s_u * np.sqrt(2.0 * a_v) * n[:, 1]
            self.uvw[:, 2] = (1.0 - a_w) * self.uvw[:, 2] + s_w * np.sqrt(2.0 * a_w) * n[:, 2]
        self.gust = self.uvw[:, 0:1] * self.along + self.uvw[:, 1:2] * self.across
        self.gust[:, 2] += self.uvw[:, 2]
        return self.gust

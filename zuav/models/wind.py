"""Wind: a steady mean wind with the low-altitude shear profile, plus Dryden turbulence (MIL-F-8785C
low-altitude model, in the MIL-HDBK-1797 discrete form JSBSim implements as ``ttMilspec``), per vehicle.

Below 1000 ft, with h the height in metres (clipped at 10 ft as JSBSim does) and W20 the wind speed at
20 ft (../shared/reference/wind-contact-ekf.md §1.2, JSBSim FGWinds.cpp citing MIL-F-8785C Figs. 10-11):

    L_u = L_v = h / (0.177 + 0.002700 h)^1.2 ,  L_w = h            (8785C scale lengths)
    sigma_w = 0.1 W20 ,  sigma_u = sigma_v = sigma_w / (0.177 + 0.002700 h)^0.4

The first-order discrete forms for a step T << tau (Yeager, NASA CR-1998-206937, eqs. 30-32, as JSBSim
FGWinds.cpp ``ttMilspec`` writes them), with tau_u = L_u / V and tau_w = L_w / V:

    u_k = (1 - T/tau_u) u_{k-1} + sigma_u sqrt(2T/tau_u) n_k
    v_k = (1 - 2T/tau_u) v_{k-1} + sigma_v sqrt(4T/tau_u) n_k
    w_k = (1 - 2T/tau_w) w_{k-1} + sigma_w sqrt(4T/tau_w) n_k

(the factor 2 is MIL-HDBK-1797's halved lateral and vertical scale lengths, 2 L_v = L_u and 2 L_w = h:
the v and w gusts decorrelate in L/(2V), u in L/V). V is the airspeed (frozen-turbulence hypothesis),
floored so that a hovering vehicle in calm air still sees slowly varying gusts. u is along the mean
wind, v across it, w vertical. Each vehicle draws from its own stream.

Near the ground the air slows: MIL-F-8785C §3.7.3.2 (wind shear) gives the mean wind below 1000 ft as
the log law W(h) = W20 ln(h / z0) / ln(20 ft / z0), with z0 = 0.15 ft for Category C flight phases
(take-off, approach, landing) and 2.0 ft otherwise. zuav applies that law *below 20 ft only*, to the
mean wind and its gusts alike, and keeps the scenario's wind above: a scenario's ``wind`` is the wind
the vehicles fly in at any height from 20 ft up (the law's growth above 20 ft is not modelled, so that
a stated wind is the wind at the mission's altitude). A parked vehicle sits in nearly still air and
climbs into the wind during take-off, as a real one does.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from zuav.models.noise import NoiseBank

FT = 0.3048
# W20 of the named intensities (JSBSim FGWinds.h, citing MIL-F-8785C Figs. 7 and 9): 15, 30, 45 kt
TURBULENCE_W20_M_S = {"none": 0.0, "light": 7.7, "moderate": 15.4, "severe": 23.1}
WIND_PROFILES = ("log", "uniform")
SHEAR_REF_HEIGHT_M = 20.0 * FT  # MIL-F-8785C §3.7.3.2: the log law's reference height, 20 ft
SHEAR_Z0_M = 0.15 * FT  # MIL-F-8785C §3.7.3.2: roughness length z0 for Category C flight phases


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


def shear_factor(h: np.ndarray) -> np.ndarray:
    """Fraction of the scenario's wind at heights h [m]: the 8785C log law below 20 ft, 1 above, 0 at z0."""
    h = np.maximum(h, SHEAR_Z0_M)
    return np.minimum(np.log(h / SHEAR_Z0_M) / np.log(SHEAR_REF_HEIGHT_M / SHEAR_Z0_M), 1.0)


class DrydenTurbulence:
    """Gust velocities (N, 3) ENU added to the mean wind, advanced every physics step."""

    def __init__(self, params: DrydenParams, noise: NoiseBank, mean_wind: np.ndarray) -> None:
        self.params = params
        self.noise = noise  # dim 3: u, v, w
        n = mean_wind.shape[0]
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

    def step(self, height: np.ndarray, airspeed: np.ndarray, dt: float) -> np.ndarray:
        """Advance by dt for vehicles at heights [m] flying at airspeed [m/s]; returns the gust (N, 3) ENU."""
        p = self.params
        h = np.maximum(height, p.min_height_m)
        l_u, l_w, s_u, s_w = scales(h, p.w20_m_s)
        airspeed = np.maximum(airspeed, p.min_airspeed_m_s)
        tau_u = l_u / airspeed  # Yeager eq. 6 (and, in eq. 31, the v gust's)
        tau_w = l_w / airspeed  # Yeager eq. 3
        n = self.noise.draw()
        if not self._started:  # start from the stationary distribution, not from calm
            self.uvw = n * np.stack([s_u, s_u, s_w], axis=1)
            self._started = True
        else:
            a_u = np.minimum(dt / tau_u, 1.0)
            a_v = np.minimum(2.0 * dt / tau_u, 1.0)
            a_w = np.minimum(2.0 * dt / tau_w, 1.0)
            self.uvw[:, 0] = (1.0 - a_u) * self.uvw[:, 0] + s_u * np.sqrt(2.0 * a_u) * n[:, 0]
            self.uvw[:, 1] = (1.0 - a_v) * self.uvw[:, 1] + s_u * np.sqrt(2.0 * a_v) * n[:, 1]
            self.uvw[:, 2] = (1.0 - a_w) * self.uvw[:, 2] + s_w * np.sqrt(2.0 * a_w) * n[:, 2]
        self.gust = self.uvw[:, 0:1] * self.along + self.uvw[:, 1:2] * self.across
        self.gust[:, 2] += self.uvw[:, 2]
        return self.gust


class WindField:
    """The wind (N, 3) ENU each vehicle's drag acts on: mean plus gusts, slowed near the ground by the
    log profile (``profile = "log"``) or not (``"uniform"``)."""

    def __init__(self, mean_wind: np.ndarray, turbulence: DrydenTurbulence, profile: str = "log") -> None:
        if profile not in WIND_PROFILES:
            raise ValueError(f"wind profile {profile!r}: expected one of {', '.join(WIND_PROFILES)}")
        self.mean = mean_wind
        self.turbulence = turbulence
        self.profile = profile
        self.wind = mean_wind.copy()
        # False when the wind is the same everywhere, always (no turbulence, no shear to apply)
        self.varies = turbulence.active or (profile == "log" and bool(np.any(mean_wind != 0.0)))

    def step(self, height: np.ndarray, vel: np.ndarray, dt: float) -> np.ndarray:
        """Advance by dt for vehicles at heights [m] moving at vel (N, 3) ENU; returns the wind (N, 3)."""
        total = self.mean
        if self.turbulence.active:
            airspeed = np.linalg.norm(vel - self.wind, axis=1)
            total = self.mean + self.turbulence.step(height, airspeed, dt)
        if self.profile == "log":
            total = shear_factor(height)[:, None] * total
        self.wind = total
        return total

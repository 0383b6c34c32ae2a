"""From what emitters put on the air to what reaches each vehicle: RF link budgets, sound spreading,
laser irradiance, projected patterns. Pure functions over vehicle positions (N, 3) ENU.

An :class:`Emission` is one emitter's state in one step (what an attacker or jammer agent publishes
on ``air/*``; the batch runtime builds the same records in-process). :func:`effects_at` adds up every
emission at every vehicle into the :class:`~zuav.models.effects.Effects` of the next step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from zuav.models.effects import NO_POWER_DBM, Effects

SPEED_OF_LIGHT = 299_792_458.0  # m/s (SI definition)
GPS_L1_HZ = 1575.42e6  # IS-GPS-200
GPS_L1_CA_NULL_TO_NULL_HZ = 2.046e6  # main lobe of the C/A code spectrum, 2 x 1.023 MHz (IS-GPS-200)
GPS_L1_CA_MIN_POWER_DBM = -128.5  # authentic signal at the antenna, IS-GPS-200 minimum received power (-158.5 dBW)
SPOOF_CAPTURE_RATIO_DB = 0.0  # counterfeit/authentic power ratio that captures tracking loops with code-phase
#   error below one chip (eta >= 1, EURASIP JWCN 2018 s13638-018-1048-y eqs. 4-6, ../shared/reference/attacks-remoteid.md §1.1)
GNSS_ANTENNA_GAIN_DBI = 0.0  # [D] isotropic; an upward patch has -5..-10 dBi toward the horizon (ibid. §1.4)

RF_KINDS = ("noise_jammer", "gnss_spoofer")
OPTICAL_KINDS = ("laser", "pattern")


@dataclass(frozen=True)
class Emission:
    """One emitter's state during one step. Which fields matter depends on ``medium`` and ``kind``."""

    emitter: str
    medium: str  # "rf" | "acoustic" | "optical"
    kind: str  # rf: noise_jammer | gnss_spoofer; acoustic: tone; optical: laser | pattern
    pos_enu: tuple[float, float, float]
    active: bool = True
    eirp_dbm: float = NO_POWER_DBM  # rf: transmitted power plus antenna gain
    center_hz: float = GPS_L1_HZ  # rf
    bandwidth_hz: float = 2.046e6  # rf
    spoof_pos_offset_enu: tuple[float, float, float] = (0.0, 0.0, 0.0)  # gnss_spoofer
    spoof_vel_offset_enu: tuple[float, float, float] = (0.0, 0.0, 0.0)
    spl_1m_db: float = NO_POWER_DBM  # acoustic: sound pressure level 1 m from the source
    freq_hz: float = 0.0  # acoustic
    power_w: float = 0.0  # optical laser: output power
    divergence_rad: float = 1e-3  # optical laser: full-angle beam divergence
    pattern_vel_enu: tuple[float, float, float] = (0.0, 0.0, 0.0)  # optical pattern: its ground speed
    radius_m: float = 0.0  # optical pattern: radius of the projected area around pos_enu (on the ground)
    extra: dict = field(default_factory=dict, compare=False)


def free_space_path_loss_db(distance_m: np.ndarray, freq_hz: float) -> np.ndarray:
    """Friis free-space loss 20 log10(4 pi d f / c) [dB] (36.4 dB + 20 log10 d at L1), d floored at 1 m."""
    d = np.maximum(np.asarray(distance_m, float), 1.0)
    return 20.0 * np.log10(d) + 20.0 * math.log10(4.0 * math.pi * freq_hz / SPEED_OF_LIGHT)


def in_gps_l1_band(center_hz: float, bandwidth_hz: float) -> bool:
    """Does an emission overlap the L1 C/A main lobe?"""
    return abs(center_hz - GPS_L1_HZ) < 0.5 * (bandwidth_hz + GPS_L1_CA_NULL_TO_NULL_HZ)


def received_power_dbm(e: Emission, pos_enu: np.ndarray, rx_gain_dbi: float = GNSS_ANTENNA_GAIN_DBI) -> np.ndarray:
    d = np.linalg.norm(pos_enu - np.asarray(e.pos_enu, float), axis=1)
    return e.eirp_dbm + rx_gain_dbi - free_space_path_loss_db(d, e.center_hz)


def _db_sum(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Power sum of two dBm arrays (-inf is no power)."""
    out = np.where(np.isneginf(a), b, np.where(np.isneginf(b), a, 0.0))
    both = ~np.isneginf(a) & ~np.isneginf(b)
    if both.any():
        out[both] = 10.0 * np.log10(10.0 ** (a[both] / 10.0) + 10.0 ** (b[both] / 10.0))
    return out


def spl_at(e: Emission, pos_enu: np.ndarray) -> np.ndarray:
    """Sound pressure level [dB] at each vehicle: spherical spreading, -20 log10(r / 1 m) (inverse square
    law; atmospheric absorption, ~0.5-1 dB/m at 20-30 kHz per ISO 9613-1, is not modelled)."""
    r = np.maximum(np.linalg.norm(pos_enu - np.asarray(e.pos_enu, float), axis=1), 1.0)
    return e.spl_1m_db - 20.0 * np.log10(r)


def laser_irradiance_w_m2(e: Emission, pos_enu: np.ndarray) -> np.ndarray:
    """Irradiance [W/m^2] of a laser pointed at each vehicle: the power over the beam's spot,
    pi (r theta / 2)^2 for full divergence theta at range r (the aperture sits inside the spot)."""
    r = np.maximum(np.linalg.norm(pos_enu - np.asarray(e.pos_enu, float), axis=1), 0.1)
    spot = math.pi * (0.5 * r * max(e.divergence_rad, 1e-6)) ** 2
    return e.power_w / np.maximum(spot, 1e-6)


def effects_at(emissions: list[Emission], pos_enu: np.ndarray, base: Effects | None = None) -> Effects:
    """The effects of every active emission at vehicles at pos_enu (N, 3).

    Jammers add up as power; the strongest in-band spoofer is the counterfeit signal the receiver
    sees; sound levels add up as power at the strongest source's frequency; laser irradiance adds up;
    a vehicle above a projected pattern sees the fastest-moving one. ``base`` (faults, say) is kept.
    """
    n = pos_enu.shape[0]
    eff = Effects.none(n)
    if base is not None:
        eff.faults = base.faults
    best_spl = np.full(n, NO_POWER_DBM)
    for e in emissions:
        if not e.active:
            continue
        if e.medium == "rf":
            if not in_gps_l1_band(e.center_hz, e.bandwidth_hz):
                continue
            p = received_power_dbm(e, pos_enu)
            if e.kind == "noise_jammer":
                eff.gnss_jam_power_dbm = _db_sum(eff.gnss_jam_power_dbm, p)
            elif e.kind == "gnss_spoofer":
                stronger = p > eff.gnss_spoof_power_dbm
                eff.gnss_spoof_power_dbm = np.where(stronger, p, eff.gnss_spoof_power_dbm)
                eff.gnss_spoof_pos_offset_enu[stronger] = e.spoof_pos_offset_enu
                eff.gnss_spoof_vel_offset_enu[stronger] = e.spoof_vel_offset_enu
        elif e.medium == "acoustic":
            spl = spl_at(e, pos_enu)
            louder = spl > best_spl
            eff.imu_acoustic_freq_hz = np.where(louder, e.freq_hz, eff.imu_acoustic_freq_hz)
            best_spl = np.maximum(best_spl, spl)
            eff.imu_acoustic_spl_db = _db_sum(eff.imu_acoustic_spl_db, spl)
        elif e.medium == "optical":
            if e.kind == "laser":
                eff.flow_laser_irradiance_w_m2 = eff.flow_laser_irradiance_w_m2 + laser_irradiance_w_m2(e, pos_enu)
            elif e.kind == "pattern":
                inside = np.hypot(pos_enu[:, 0] - e.pos_enu[0], pos_enu[:, 1] - e.pos_enu[1]) <= e.radius_m
                faster = inside & (np.linalg.norm(eff.flow_pattern_vel_enu, axis=1)
                                   < np.linalg.norm(e.pattern_vel_enu))
                eff.flow_pattern_vel_enu[faster] = e.pattern_vel_enu
    return eff

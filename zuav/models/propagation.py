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
# Spectral separation coefficient Q of a jammer's waveform against the C/A code (Kaplan & Hegarty,
# *Understanding GPS*, via ../shared/reference/attacks-remoteid.md §1.4): CW 1, matched spectrum ~1.5, broadband 2
WAVEFORM_Q = {"cw": 1.0, "matched": 1.5, "broadband": 2.0}
BROADBAND_Q = WAVEFORM_Q["broadband"]
# Civil "personal privacy" jammers sweep a chirp across L1 (Mitch et al., "Signal characteristics of civil
# GPS jammers", ION GNSS 2011: every one of the jammers they measured swept, over roughly 10-20 MHz with
# sweep periods of about 10 us); [D] 15 MHz by default
CHIRP_SWEEP_HZ = 15e6
MAX_CHIRP_Q = 100.0  # a 100-MHz sweep: beyond any L1 front end's band
# What counts as an emission *reaching* a vehicle (summary.json's ``attacks``) [D]: a jammer that costs
# at least 1 dB of C/N0, a spoofer that captures the receiver, sound of at least 100 dB SPL at the IMU
# (the low end of the 100-140 dB at which MEMS gyros respond, ibid. §2.5), any laser light on the
# camera, a pattern below it.
REACH_JAM_DEGRADATION_DB = 1.0
REACH_SPL_DB = 100.0
RECEIVER_NOISE_DENSITY_DBM_HZ = -171.5  # thermal -174 dBm/Hz plus a 2.5 dB noise figure (Kaplan & Hegarty)
CA_CHIP_RATE = 1.023e6  # chips/s, IS-GPS-200
OPTICAL_KINDS = ("laser", "pattern")


@dataclass(frozen=True)
class Emission:
    """One emitter's state during one step. Which fields matter depends on ``medium`` and ``kind``."""

    emitter: str
    medium: str  # "rf" | "acoustic" | "optical" | "magnetic"
    kind: str  # rf: noise_jammer | gnss_spoofer; acoustic: tone; optical: laser | pattern | lidar-spoof; magnetic: coil
    pos_enu: tuple[float, float, float]
    active: bool = True
    eirp_dbm: float = NO_POWER_DBM  # rf: transmitted power plus antenna gain
    center_hz: float = GPS_L1_HZ  # rf
    bandwidth_hz: float = 2.046e6  # rf
    waveform_q: float = BROADBAND_Q  # rf jammer: spectral separation coefficient (WAVEFORM_Q)
    # gnss_spoofer: the counterfeit encodes each captured victim's truth plus these offsets (a spoofer that
    # tracks its victims); with spoof_absolute, every captured receiver reports spoof_pos_enu / spoof_vel_enu
    # instead (one transmitter: every victim computes the same position, Tippenhauer et al. CCS 2011);
    # with victims, only those vehicle ids are affected, each by its own offsets (an idealised injector)
    spoof_pos_offset_enu: tuple[float, float, float] = (0.0, 0.0, 0.0)
    spoof_vel_offset_enu: tuple[float, float, float] = (0.0, 0.0, 0.0)
    spoof_absolute: bool = False
    spoof_pos_enu: tuple[float, float, float] = (0.0, 0.0, 0.0)
    spoof_vel_enu: tuple[float, float, float] = (0.0, 0.0, 0.0)
    spoof_eph_m: float = 0.0  # accuracy the counterfeit reports (0: what the receiver computes)
    spoof_time_offset_s: float = 0.0  # the receiver's clock error the counterfeit encodes (time-only spoofing)
    victims: tuple[int, ...] = ()
    victim_pos_offsets: tuple[tuple[float, float, float], ...] = ()
    victim_vel_offsets: tuple[tuple[float, float, float], ...] = ()
    spl_1m_db: float = NO_POWER_DBM  # acoustic: sound pressure level 1 m from the source
    freq_hz: float = 0.0  # acoustic
    # acoustic: the tone's negative half-cycles relative to its positive ones, as the attacker keys it
    # (Tu et al., USENIX Security 2018): 1 a plain tone (denial of service), 0 switching (one-signed: a
    # mean bias of A/pi), in between side-swing (an asymmetric swing)
    keying: float = 1.0
    power_w: float = 0.0  # optical laser: output power
    divergence_rad: float = 1e-3  # optical laser: full-angle beam divergence
    pattern_vel_enu: tuple[float, float, float] = (0.0, 0.0, 0.0)  # optical pattern: its ground speed
    radius_m: float = 0.0  # optical pattern: radius of the projected area around pos_enu (on the ground)
    moment_am2: tuple[float, float, float] = (0.0, 0.0, 0.0)  # magnetic coil: its dipole moment, ENU A m^2
    # optical lidar-spoof (Cao et al., CCS 2019; Cao et al., USENIX Security 2023): pulses fired at a
    # scanning lidar, timed to its own, put false returns standoff_m in front of the spoofer along its
    # line to the victim (a phantom standing still there, "inject") or blank the true ones ("remove"), in
    # the bins within width_deg around the spoofer's bearing, for victims within reach_m
    standoff_m: float = 5.0
    width_deg: float = 8.0  # Cao et al. 2019: the injected points span ~8 deg of azimuth
    lidar_mode: str = "inject"
    reach_m: float = 30.0
    range_offset_m: float = 0.0  # optical range-spoof: what it adds to a downward rangefinder's distance
    extra: dict = field(default_factory=dict, compare=False)


def free_space_path_loss_db(distance_m: np.ndarray, freq_hz: float) -> np.ndarray:
    """Friis free-space loss 20 log10(4 pi d f / c) [dB] (36.4 dB + 20 log10 d at L1), d floored at 1 m."""
    d = np.maximum(np.asarray(distance_m, float), 1.0)
    return 20.0 * np.log10(d) + 20.0 * math.log10(4.0 * math.pi * freq_hz / SPEED_OF_LIGHT)


def in_gps_l1_band(center_hz: float, bandwidth_hz: float) -> bool:
    """Does an emission overlap the L1 C/A main lobe?"""
    return abs(center_hz - GPS_L1_HZ) < 0.5 * (bandwidth_hz + GPS_L1_CA_NULL_TO_NULL_HZ)


@dataclass(frozen=True)
class RfChannel:
    """How a terrestrial emitter's L1 signal reaches a GNSS antenna (``[sensors] gnss_antenna``,
    ``[atmosphere] rf_propagation``): the antenna's gain toward it and whether the ground's reflection is
    added. The satellites' C/N0 model already holds the antenna's gain toward the sky."""

    antenna: str = "isotropic"  # or "patch": an upward patch on a ground plane (patch_gain_dbi)
    propagation: str = "free-space"  # or "two-ray": the direct ray plus the ground's reflection
    # the counterfeit power at the antenna that takes the receivers (zuav.models.sensors.gnss.capture_power_dbm;
    # the default: the IS-GPS-200 minimum, the minimum-power rule)
    capture_power_dbm: float = GPS_L1_CA_MIN_POWER_DBM + SPOOF_CAPTURE_RATIO_DB


RF_CHANNEL = RfChannel()
# an upward L1 patch on a ground plane, by the angle from its zenith: +3 dBic at zenith, -7 dBi at the
# horizon (-5 to -10 dBi, Kaplan & Hegarty via attacks-remoteid.md §1.4), down to a back lobe of -20 dBi [D:
# a ground plane's front-to-back ratio of ~20-25 dB] reached 30 degrees below the horizon; the antenna level
PATCH_ZENITH_DBI = 3.0
PATCH_HORIZON_DBI = -7.0
PATCH_BACK_DBI = -20.0
GROUND_REFLECTION = -1.0  # the ground's reflection coefficient at grazing incidence (Rappaport, Wireless Communications §4.6)


def patch_gain_dbi(off_zenith_rad: np.ndarray) -> np.ndarray:
    """Gain [dBi] of an upward patch toward a direction off_zenith_rad from its zenith (0..pi)."""
    th = np.degrees(np.asarray(off_zenith_rad, float))
    above = PATCH_ZENITH_DBI + (PATCH_HORIZON_DBI - PATCH_ZENITH_DBI) * (np.minimum(th, 90.0) / 90.0) ** 2
    below = PATCH_HORIZON_DBI + (PATCH_BACK_DBI - PATCH_HORIZON_DBI) * np.clip((th - 90.0) / 30.0, 0.0, 1.0)
    return np.where(th <= 90.0, above, below)


def _gain_toward(rf: RfChannel, delta_up: np.ndarray, dist: np.ndarray, rx_gain_dbi: float) -> np.ndarray:
    if rf.antenna != "patch":
        return np.full(np.shape(dist), rx_gain_dbi)
    return patch_gain_dbi(np.arccos(np.clip(delta_up / np.maximum(dist, 1e-9), -1.0, 1.0)))


def received_power_dbm(e: Emission, pos_enu: np.ndarray, rx_gain_dbi: float = GNSS_ANTENNA_GAIN_DBI,
                       rf: RfChannel = RF_CHANNEL) -> np.ndarray:
    """Power [dBm] of e at receivers at pos_enu (N, 3): free space with the antenna's gain toward the
    emitter; with two-ray propagation the ground's reflection (from the emitter's image below z = 0, at the
    antenna's gain toward it) adds to the direct ray as a field, F = |1 + G_r / G_d d / d_r Gamma e^(-jk dd)|^2."""
    src = np.asarray(e.pos_enu, float)
    rel = pos_enu - src
    d = np.linalg.norm(rel, axis=1)
    g_direct = _gain_toward(rf, -rel[:, 2], d, rx_gain_dbi)  # the emitter seen from the antenna
    p = e.eirp_dbm + g_direct - free_space_path_loss_db(d, e.center_hz)
    if rf.propagation != "two-ray":
        return p
    image = src * np.array([1.0, 1.0, -1.0])
    rel_r = pos_enu - image
    d_r = np.linalg.norm(rel_r, axis=1)
    g_refl = _gain_toward(rf, -rel_r[:, 2], d_r, rx_gain_dbi)
    k = 2.0 * math.pi * e.center_hz / SPEED_OF_LIGHT
    amp = 10.0 ** ((g_refl - g_direct) / 20.0) * np.maximum(d, 1.0) / np.maximum(d_r, 1.0) * GROUND_REFLECTION
    field = 1.0 + amp * np.exp(-1j * k * (d_r - d))
    return p + 10.0 * np.log10(np.maximum(np.abs(field) ** 2, 1e-12))


def _db_sum(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Power sum of two dBm arrays (-inf is no power)."""
    out = np.where(np.isneginf(a), b, np.where(np.isneginf(b), a, 0.0))
    both = ~np.isneginf(a) & ~np.isneginf(b)
    if both.any():
        out[both] = 10.0 * np.log10(10.0 ** (a[both] / 10.0) + 10.0 ** (b[both] / 10.0))
    return out


@dataclass(frozen=True)
class Atmosphere:
    """The air sound crosses (``[atmosphere]``): ISO 9613-1's reference conditions by default."""

    temperature_c: float = 20.0  # ISO 9613-1 reference air temperature, 293.15 K
    humidity_pct: float = 50.0  # relative humidity
    pressure_kpa: float = 101.325  # ISO 9613-1 reference atmospheric pressure
    sound_absorption: bool = True  # False: spherical spreading alone (what the literature's range figures assume)


ATMOSPHERE = Atmosphere()
ISO9613_T0_K = 293.15  # reference temperature (ISO 9613-1 §3)
ISO9613_T01_K = 273.16  # triple-point isotherm (ISO 9613-1 Annex B)
ISO9613_PR_KPA = 101.325  # reference pressure


def sound_absorption_db_m(freq_hz, atm: Atmosphere = ATMOSPHERE):
    """Pure-tone atmospheric absorption [dB/m], ISO 9613-1:1993 eqs. (3)-(5) with the water vapour
    concentration of Annex B: classical and rotational losses plus the vibrational relaxation of oxygen
    and nitrogen. At 20 degC and 50 % RH: 0.52 dB/m at 20 kHz, 0.81 at 27 kHz, 0.94 at 30 kHz
    (tests/test_acoustic_range.py checks it against ISO 9613-2's Table 2)."""
    f = np.asarray(freq_hz, float)
    t = atm.temperature_c + 273.15
    pa = atm.pressure_kpa / ISO9613_PR_KPA
    tr = t / ISO9613_T0_K
    c = -6.8346 * (ISO9613_T01_K / t) ** 1.261 + 4.6151
    h = atm.humidity_pct * 10.0 ** c / pa  # molar concentration of water vapour, %
    fr_o = pa * (24.0 + 4.04e4 * h * (0.02 + h) / (0.391 + h))
    fr_n = pa * tr ** -0.5 * (9.0 + 280.0 * h * math.exp(-4.170 * (tr ** (-1.0 / 3.0) - 1.0)))
    return 8.686 * f * f * (1.84e-11 / pa * tr ** 0.5 + tr ** -2.5 * (
        0.01275 * math.exp(-2239.1 / t) / (fr_o + f * f / fr_o)
        + 0.1068 * math.exp(-3352.0 / t) / (fr_n + f * f / fr_n)))


def spl_at(e: Emission, pos_enu: np.ndarray, atm: Atmosphere = ATMOSPHERE) -> np.ndarray:
    """Sound pressure level [dB] at each vehicle: spherical spreading from 1 m, -20 log10(r / 1 m), and
    the air's absorption over the path beyond it, alpha(f) (r - 1 m) (ISO 9613-1; ISO 9613-2 eq. (8))."""
    r = np.maximum(np.linalg.norm(pos_enu - np.asarray(e.pos_enu, float), axis=1), 1.0)
    spl = e.spl_1m_db - 20.0 * np.log10(r)
    if atm.sound_absorption:
        spl = spl - float(sound_absorption_db_m(e.freq_hz, atm)) * (r - 1.0)
    return spl


def sound_reach_m(spl_1m_db: float, freq_hz: float, level_db: float, atm: Atmosphere = ATMOSPHERE) -> float:
    """The distance at which a source of spl_1m_db at freq_hz falls to level_db (spreading and absorption)."""
    if not math.isfinite(spl_1m_db) or spl_1m_db <= level_db:
        return 0.0 if not math.isfinite(spl_1m_db) else 1.0
    spread_only = 10.0 ** ((spl_1m_db - level_db) / 20.0)
    a = float(sound_absorption_db_m(freq_hz, atm)) if atm.sound_absorption else 0.0
    if a <= 0.0:
        return spread_only
    lo, hi = 1.0, spread_only  # SPL falls monotonically with r: bisect
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if spl_1m_db - 20.0 * math.log10(mid) - a * (mid - 1.0) > level_db:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


MU0_OVER_4PI = 1e-7  # T m / A (the magnetic constant over 4 pi, SI)
# [D] a coil "reaches" a magnetometer where its field is 10 % of the Earth's (~5 uT of ~50 uT, WMM): a
# heading error of several degrees
REACH_MAG_FIELD_T = 5e-6


def dipole_field_t(e: Emission, pos_enu: np.ndarray) -> np.ndarray:
    """(N, 3) T ENU: a coil's field as a magnetic dipole, B = mu0 / (4 pi r^3) (3 (m . r) r - m) with r the
    unit vector from it (the far field of a loop, good from a few coil radii; r floored at 0.1 m)."""
    d = pos_enu - np.asarray(e.pos_enu, float)
    r = np.maximum(np.linalg.norm(d, axis=1), 0.1)
    u = d / r[:, None]
    m = np.asarray(e.moment_am2, float)
    return MU0_OVER_4PI / r[:, None] ** 3 * (3.0 * (u @ m)[:, None] * u - m[None, :])


def chirp_q(sweep_hz: float = CHIRP_SWEEP_HZ) -> float:
    """The spectral separation coefficient of a chirp swept linearly over sweep_hz around L1. Its sweep
    (~10 us) is far shorter than the receiver's 1-ms coherent integration, so the correlator sees its mean
    spectrum, flat over the sweep: Betz's kappa = (1 / B) int_{-B/2}^{B/2} G_CA(f) df with the C/A code's
    T_c sinc^2(pi f T_c), and Q = 1 / (R_c kappa) (Kaplan & Hegarty's Q, their (C/N0)_eff formula). A
    2.046-MHz sweep (the main lobe) gives ~2.2, broadband noise's Q; 15 MHz gives ~15: per watt a chirp
    degrades C/N0 8.8 dB less than noise matched to the main lobe."""
    b = float(sweep_hz)
    tc = 1.0 / CA_CHIP_RATE
    f = np.linspace(-b / 2.0, b / 2.0, 20001)
    g = tc * np.sinc(f * tc) ** 2  # np.sinc(x) = sin(pi x) / (pi x)
    inband = float(np.sum(0.5 * (g[1:] + g[:-1]) * np.diff(f)))
    return min(b / (CA_CHIP_RATE * inband), MAX_CHIRP_Q)


def laser_irradiance_w_m2(e: Emission, pos_enu: np.ndarray) -> np.ndarray:
    """Irradiance [W/m^2] of a laser pointed at each vehicle: the power over the beam's spot,
    pi (r theta / 2)^2 for full divergence theta at range r (the aperture sits inside the spot)."""
    r = np.maximum(np.linalg.norm(pos_enu - np.asarray(e.pos_enu, float), axis=1), 0.1)
    spot = math.pi * (0.5 * r * max(e.divergence_rad, 1e-6)) ** 2
    return e.power_w / np.maximum(spot, 1e-6)


def jam_degradation_db(jam_power_dbm: np.ndarray, q: float = BROADBAND_Q) -> np.ndarray:
    """C/N0 lost to a jammer received at J dBm: 10 log10(1 + J / (N0 Q R_c)) (Kaplan & Hegarty)."""
    jn0 = 10.0 ** ((np.asarray(jam_power_dbm, float) - RECEIVER_NOISE_DENSITY_DBM_HZ) / 10.0)
    return 10.0 * np.log10(1.0 + jn0 / (q * CA_CHIP_RATE))


def jamming_radius_m(eirp_dbm: float, rx_gain_dbi: float, js_max_db: float) -> float:
    """Free-space distance inside which a jammer's J/S exceeds js_max_db against the authentic signal
    at its IS-GPS-200 minimum: 10^((EIRP + G_R - (S + J/S_max) - FSPL(1 m)) / 20) (ibid. §1.4)."""
    fspl_1m = float(free_space_path_loss_db(1.0, GPS_L1_HZ))
    return 10.0 ** ((eirp_dbm + rx_gain_dbi - (GPS_L1_CA_MIN_POWER_DBM + js_max_db) - fspl_1m) / 20.0)


def tracking_loss_js_db(q: float, cn0_dbhz: float = 45.0, threshold_dbhz: float = 28.0) -> float:
    """J/S [dB] at which (C/N0)_eff falls to the PLL threshold: 10 log10(Q R_c (1/thr - 1/(C/N0)))
    (32.0 / 33.8 / 35.0 dB for CW / matched / broadband at 45 dB-Hz, ibid. §1.4)."""
    return 10.0 * math.log10(q * CA_CHIP_RATE * (10.0 ** (-threshold_dbhz / 10.0) - 10.0 ** (-cn0_dbhz / 10.0)))


def effect_radius_m(e: Emission, atm: Atmosphere = ATMOSPHERE, receiver: str = "textbook",
                    capture: str = "minimum-power") -> float:
    """How far an emission does what it is for, in free space (the sphere a recording draws around it):
    a jammer takes the receiver's fix away (zuav.models.sensors.gnss.fix_loss_radius_m: the receiver's own
    model, not a textbook J/S), a spoofer captures receivers (the receiver's capture rule), a sound source reaches REACH_SPL_DB, a
    pattern covers its radius; 0 for what does not act on GNSS out of band, and for lasers (aimed).
    receiver, capture: the scenario's GNSS receiver class (its thresholds decide where the fix goes) and
    capture rule (where a spoofer takes the solution)."""
    if e.medium == "rf":
        if not in_gps_l1_band(e.center_hz, e.bandwidth_hz) or not math.isfinite(e.eirp_dbm):
            return 0.0
        if e.kind == "noise_jammer":  # where zuav's receiver (its sky, thresholds and noise) loses its fix
            from zuav.models.sensors.gnss import fix_loss_radius_m, receiver_params

            return fix_loss_radius_m(e.eirp_dbm, e.waveform_q, receiver_params(receiver),
                                     rx_gain_dbi=GNSS_ANTENNA_GAIN_DBI)
        if capture == "minimum-power":
            return jamming_radius_m(e.eirp_dbm, GNSS_ANTENNA_GAIN_DBI, SPOOF_CAPTURE_RATIO_DB)
        import dataclasses

        from zuav.models.sensors.gnss import capture_power_dbm, receiver_params

        need = capture_power_dbm(dataclasses.replace(receiver_params(receiver), capture=capture))
        fspl_1m = float(free_space_path_loss_db(1.0, GPS_L1_HZ))
        return 10.0 ** ((e.eirp_dbm + GNSS_ANTENNA_GAIN_DBI - need - fspl_1m) / 20.0)
    if e.medium == "acoustic":
        return sound_reach_m(e.spl_1m_db, e.freq_hz, REACH_SPL_DB, atm)
    if e.kind in ("lidar-spoof", "range-spoof"):
        return e.reach_m
    if e.medium == "magnetic":  # on the dipole's axis, where it is strongest: 2 mu0 m / (4 pi r^3)
        m = float(np.linalg.norm(e.moment_am2))
        return (2.0 * MU0_OVER_4PI * m / REACH_MAG_FIELD_T) ** (1.0 / 3.0) if m > 0 else 0.0
    return e.radius_m if e.kind == "pattern" else 0.0


def effects_at(emissions: list[Emission], pos_enu: np.ndarray, base: Effects | None = None,
               ids: list[int] | np.ndarray | None = None, atm: Atmosphere = ATMOSPHERE,
               rf: RfChannel = RF_CHANNEL) -> Effects:
    """The effects of every active emission at vehicles at pos_enu (N, 3) with vehicle ids ``ids``.

    Jammers add up as power (each scaled to the broadband-equivalent power by its waveform's Q); the
    strongest in-band spoofer is the counterfeit signal the receiver sees; sound levels add up as
    power at the strongest source's frequency; laser irradiance adds up; a vehicle above a projected
    pattern sees the fastest-moving one. ``base`` (faults, say) is kept. ``eff.sources`` lists, per
    emission, the vehicles it reached (REACH_* thresholds).
    """
    n = pos_enu.shape[0]
    eff = Effects.none(n)
    if base is not None:
        eff.faults = base.faults
    best_spl = np.full(n, NO_POWER_DBM)
    best_irr = np.zeros(n)  # the strongest laser at each vehicle so far (a camera sees where it is)
    for e in sorted(emissions, key=lambda e: e.emitter):  # one order whatever order they arrived in
        if not e.active:
            continue
        reached = None
        if e.medium == "rf":
            if not in_gps_l1_band(e.center_hz, e.bandwidth_hz):
                continue  # other bands act on radio links (zuav.models.link), not on GNSS
            p = received_power_dbm(e, pos_enu, rf=rf)
            if e.kind == "noise_jammer":
                p_eq = p + 10.0 * math.log10(BROADBAND_Q / max(e.waveform_q, 1e-3))
                eff.gnss_jam_power_dbm = _db_sum(eff.gnss_jam_power_dbm, p_eq)
                reached = jam_degradation_db(p_eq) >= REACH_JAM_DEGRADATION_DB
            elif e.kind == "gnss_spoofer":
                stronger = p > eff.gnss_spoof_power_dbm
                if e.victims:
                    row = {int(v): i for i, v in enumerate(ids if ids is not None else range(1, n + 1))}
                    aimed = np.zeros(n, dtype=bool)
                    for vid, po, vo in zip(e.victims, e.victim_pos_offsets, e.victim_vel_offsets):
                        if vid in row:
                            aimed[row[vid]] = True
                            eff.gnss_spoof_pos_offset_enu[row[vid]] = po
                            eff.gnss_spoof_vel_offset_enu[row[vid]] = vo
                    stronger &= aimed
                else:
                    eff.gnss_spoof_pos_offset_enu[stronger] = e.spoof_pos_offset_enu
                    eff.gnss_spoof_vel_offset_enu[stronger] = e.spoof_vel_offset_enu
                eff.gnss_spoof_power_dbm = np.where(stronger, p, eff.gnss_spoof_power_dbm)
                eff.gnss_spoof_absolute[stronger] = e.spoof_absolute
                eff.gnss_spoof_pos_enu[stronger] = e.spoof_pos_enu
                eff.gnss_spoof_vel_enu[stronger] = e.spoof_vel_enu
                eff.gnss_spoof_eph_m[stronger] = e.spoof_eph_m
                eff.gnss_spoof_time_offset_s[stronger] = e.spoof_time_offset_s
                reached = stronger & (p >= rf.capture_power_dbm)
        elif e.medium == "acoustic":
            spl = spl_at(e, pos_enu, atm)
            louder = spl > best_spl
            eff.imu_acoustic_freq_hz = np.where(louder, e.freq_hz, eff.imu_acoustic_freq_hz)
            eff.imu_acoustic_keying = np.where(louder, e.keying, eff.imu_acoustic_keying)
            best_spl = np.maximum(best_spl, spl)
            eff.imu_acoustic_spl_db = _db_sum(eff.imu_acoustic_spl_db, spl)
            reached = spl >= REACH_SPL_DB
        elif e.medium == "optical":
            if e.kind == "laser":
                irr = laser_irradiance_w_m2(e, pos_enu)
                brighter = irr > best_irr
                eff.flow_laser_from_enu[brighter] = e.pos_enu
                best_irr = np.maximum(best_irr, irr)
                eff.flow_laser_irradiance_w_m2 = eff.flow_laser_irradiance_w_m2 + irr
                reached = irr > 0.0
            elif e.kind == "pattern":
                inside = np.hypot(pos_enu[:, 0] - e.pos_enu[0], pos_enu[:, 1] - e.pos_enu[1]) <= e.radius_m
                faster = inside & (np.linalg.norm(eff.flow_pattern_vel_enu, axis=1)
                                   < np.linalg.norm(e.pattern_vel_enu))
                eff.flow_pattern_vel_enu[faster] = e.pattern_vel_enu
                # what a camera sees: the pattern that moves fastest, or where none moves, the first
                shown = faster | (inside & (eff.flow_pattern_radius_m == 0.0))
                eff.flow_pattern_center_enu[shown] = e.pos_enu
                eff.flow_pattern_radius_m[shown] = e.radius_m
                reached = inside
            elif e.kind == "lidar-spoof":
                d = np.linalg.norm(pos_enu - np.asarray(e.pos_enu, float), axis=1)
                # the nearest spoofer within reach is the one whose pulses a lidar's receiver takes
                closer = (d <= e.reach_m) & (d < np.linalg.norm(eff.lidar_spoof_from_enu - pos_enu, axis=1))
                eff.lidar_spoof_from_enu[closer] = e.pos_enu
                eff.lidar_spoof_range_m[closer] = np.maximum(d[closer] - e.standoff_m, 0.1)
                eff.lidar_spoof_half_width_rad[closer] = math.radians(0.5 * e.width_deg)
                eff.lidar_spoof_remove[closer] = e.lidar_mode == "remove"
                reached = d <= e.reach_m
            elif e.kind == "range-spoof":
                d = np.linalg.norm(pos_enu - np.asarray(e.pos_enu, float), axis=1)
                closer = (d <= e.reach_m) & (d < np.linalg.norm(eff.range_spoof_from_enu - pos_enu, axis=1))
                eff.range_spoof_from_enu[closer] = e.pos_enu
                eff.range_spoof_offset_m[closer] = e.range_offset_m
                eff.range_spoof_radius_m[closer] = e.radius_m
                reached = d <= e.reach_m  # within reach; whether its light enters the receiver is the sensor's
        elif e.medium == "magnetic":
            b = dipole_field_t(e, pos_enu)
            eff.mag_field_enu_t = eff.mag_field_enu_t + b
            reached = np.linalg.norm(b, axis=1) >= REACH_MAG_FIELD_T
        if reached is not None and reached.any():
            eff.sources.append((e.emitter, e.kind, reached))
    return eff

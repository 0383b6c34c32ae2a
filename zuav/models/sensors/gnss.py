"""GNSS receiver: WGS84 position, NED velocity, fix quality from a simple constellation.

Each visible satellite has a carrier-to-noise density C/N0 that falls with elevation; an RF jammer
(attacks, later) lowers the effective C/N0 through (C/N0)_eff = [(C/N0)^-1 + (J/S)/(Q R_c)]^-1
(Kaplan & Hegarty, *Understanding GPS*), here written with the received jammer power. A satellite is tracked while its C/N0 stays above the PLL
threshold and re-acquired only above the higher acquisition threshold (hysteresis). The tracked set
gives the DOPs; the DOPs and the code-tracking noise at the mean C/N0 scale the position noise.
A satellite lost within the last reacquire_window_s comes back at the reacquisition threshold, one lost
longer at the (hot-start) acquisition threshold. The thresholds are a receiver class's
(`RECEIVER_CLASSES`, the scenario's `[sensors] gnss_receiver`): a conventional receiver's textbook PLL
figures, or a u-blox M8's datasheet sensitivities in dBm turned into C/N0 with the receiver's noise density.
The constellation is frozen for the run (minutes of flight), the same sky for every vehicle.

A counterfeit signal (a spoofer) that reaches the antenna stronger than the IS-GPS-200 minimum power
captures the tracking loops (power ratio >= 1, zuav.models.propagation.SPOOF_CAPTURE_RATIO_DB); the
receiver then reports the solution the counterfeit encodes (the truth plus the spoofer's offset), every
channel at the counterfeit's higher C/N0 ([sensors] gnss_capture = "minimum-power", the default).

With gnss_capture = "per-satellite" the counterfeit, which carries every satellite's code at one power,
captures the tracking loop of each channel whose authentic signal it exceeds (power ratio >= 1,
zuav.models.propagation.SPOOF_CAPTURE_RATIO_DB), judged against that satellite's own power at the
antenna (its C/N0 plus the noise density: -123.8 dBm at zenith to -134.8 dBm low in zuav's sky), and
that channel then reports the counterfeit's C/N0. When the captured channels are at least four and a
majority of those in view [D: the minority is what the receiver's consistency check (RAIM) drops], the
receiver reports the solution the counterfeit encodes (the truth plus the spoofer's offset); with fewer,
the captured channels are the outliers, dropped, and the solution stays authentic. At capture the loops
lose lock while they are pulled off (Tractor Beam, Noh et al., ACM TOPS 2019, report a brief GPS error at
the onset): for capture_transient_s the captured channels track nothing, and the fix is what the others
give.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from zuav.models.effects import Effects, FaultState
from zuav.models.frames import GeodeticOrigin, enu_to_ned
from zuav.models.noise import NoiseBank
from zuav.models.propagation import GPS_L1_CA_MIN_POWER_DBM, SPOOF_CAPTURE_RATIO_DB
from zuav.models.sensors.base import Truth

PX4_POS_TAU_S = -0.125 / math.log(0.76)  # 0.456 s, PX4 sensor_gps_sim position correlation at 8 Hz
PX4_VEL_TAU_S = -0.125 / math.log(0.54)  # 0.203 s, its velocity correlation
# Receiver-side jamming indicator [D]: u-blox reports jamInd 0-255 and PX4 maps it to jamming_state
# (msg/SensorGps.msg); here it is the C/N0 lost to interference, 255 at 30 dB (tracking gone), warning at
# 3 dB (half the signal-to-noise), critical at 10 dB (the weakest satellites drop below the PLL threshold)
JAM_INDICATOR_PER_DB = 255.0 / 30.0
JAM_WARNING_DB = 3.0
JAM_CRITICAL_DB = 10.0
CHIP_RATE = 1.023e6  # GPS L1 C/A chips per second (IS-GPS-200)
CHIP_LENGTH_M = 299_792_458.0 / CHIP_RATE  # 293.05 m

# (azimuth, elevation) in degrees of the satellites in view: a typical open-sky geometry of 12
# satellites spread in azimuth, 3 of them below 20 deg elevation. [D]
DEFAULT_SKY = (
    (0.0, 78.0), (40.0, 35.0), (95.0, 58.0), (140.0, 22.0), (185.0, 47.0), (230.0, 14.0),
    (275.0, 62.0), (320.0, 28.0), (15.0, 18.0), (165.0, 71.0), (255.0, 36.0), (110.0, 12.0),
)


@dataclass(frozen=True)
class GnssParams:
    rate_hz: float = 10.0  # u-blox M9N/F9P navigation rate setting (up to 25 Hz per datasheets)
    sigma_h_m: float = 0.3  # [D] per-axis horizontal noise with all satellites, a u-blox F9-class receiver with SBAS
    sigma_v_m: float = 0.5  # [D] vertical noise, ~1.7x horizontal as VDOP/HDOP in open sky
    sigma_vel_m_s: float = 0.05  # u-blox ZED-F9P datasheet velocity accuracy 0.05 m/s
    # Correlation time of the errors (first-order Gauss-Markov); 0 = white. PX4 sensor_gps_sim correlates
    # position n_k = 0.76 n_{k-1} + ... and velocity 0.54 at its 8 Hz, i.e. tau = -0.125 s / ln(phi):
    # PX4_POS_TAU_S / PX4_VEL_TAU_S, a scenario's `sensors.gnss_correlated_errors = true`. Off by default:
    # the EKF fuses GNSS as white noise and, with correlated errors, is overconfident in attitude and
    # accelerometer bias while hovering (docs/architecture.md).
    pos_error_tau_s: float = 0.0
    vel_error_tau_s: float = 0.0
    cn0_zenith_dbhz: float = 48.0  # open-sky L1 C/A C/N0 40-50 dB-Hz (Kaplan & Hegarty)
    cn0_horizon_dbhz: float = 35.0  # low-elevation C/N0 (~35 dB-Hz, ibid.)
    receiver: str = "textbook"  # the receiver class the thresholds below are of (RECEIVER_CLASSES)
    track_threshold_dbhz: float = 28.0  # PLL tracking threshold 25-28 dB-Hz (ibid.)
    acquire_threshold_dbhz: float = 33.0  # acquisition threshold 30-35 dB-Hz (ibid.)
    reacquire_threshold_dbhz: float = 33.0  # reacquisition after a short loss: a conventional receiver's is its acquisition's
    reacquire_window_s: float = 10.0  # [D] a loss shorter than this is reacquired (the receiver still has its code and Doppler)
    # how a counterfeit captures the receiver: "minimum-power" (against the IS-GPS-200 minimum, every channel)
    # or "per-satellite" (against each satellite's own power, the majority deciding the solution)
    capture: str = "minimum-power"
    capture_transient_s: float = 1.0  # [D] per-satellite: loss of lock at capture while the loops are pulled off
    jammer_q: float = 2.0  # spectral separation coefficient, broadband noise jammer (ibid.)
    noise_density_dbm_hz: float = -171.5  # thermal -174 dBm/Hz plus a 2.5 dB noise figure (ibid.)

    @staticmethod
    def ideal() -> "GnssParams":
        return GnssParams(sigma_h_m=0.0, sigma_v_m=0.0, sigma_vel_m_s=0.0)


# Receiver classes: name -> (tracking, reacquisition, hot-start acquisition) sensitivity in dBm, or None for
# the textbook C/N0 thresholds above.
# u-blox M8 (MAX-M8Q / NEO-M8 data sheets, GPS column): tracking and navigation -166 dBm, reacquisition -160 dBm,
#   hot start -157 dBm (cold start -148 dBm, not modelled: receivers start tracking). With the -171.5 dBm/Hz
#   noise density that is 5.5 / 11.5 / 14.5 dB-Hz: the long integration of a high-sensitivity receiver.
RECEIVER_CLASSES: dict[str, tuple[float, float, float] | None] = {
    "textbook": None,
    "ublox-m8": (-166.0, -160.0, -157.0),
}


def receiver_params(name: str, base: GnssParams | None = None) -> GnssParams:
    """base (default GnssParams()) with the thresholds of receiver class ``name``."""
    import dataclasses

    p = base or GnssParams()
    if name not in RECEIVER_CLASSES:
        raise ValueError(f"unknown GNSS receiver class {name!r}; known: {', '.join(RECEIVER_CLASSES)}")
    dbm = RECEIVER_CLASSES[name]
    if dbm is None:
        return dataclasses.replace(p, receiver=name)
    track, reacq, acq = (x - p.noise_density_dbm_hz for x in dbm)
    return dataclasses.replace(p, receiver=name, track_threshold_dbhz=track, reacquire_threshold_dbhz=reacq,
                               acquire_threshold_dbhz=acq)


def nominal_cn0_dbhz(params: GnssParams, sky: tuple = DEFAULT_SKY) -> np.ndarray:
    """(S,) each satellite's C/N0 without interference: linear in the sine of its elevation from the
    horizon value at 5 degrees to the zenith value."""
    el = np.radians([s[1] for s in sky])
    sin_min = math.sin(math.radians(5.0))
    frac = (np.sin(el) - sin_min) / (1.0 - sin_min)
    return params.cn0_horizon_dbhz + (params.cn0_zenith_dbhz - params.cn0_horizon_dbhz) * frac


def capture_power_dbm(params: GnssParams | None = None, sky: tuple = DEFAULT_SKY) -> float:
    """The counterfeit power [dBm] at the antenna from which this receiver reports the counterfeit's
    solution: with per-satellite capture, over (by the capture ratio) at least four satellites and a
    majority of those in view; else over the IS-GPS-200 minimum."""
    p = params or GnssParams()
    if p.capture != "per-satellite":
        return GPS_L1_CA_MIN_POWER_DBM + SPOOF_CAPTURE_RATIO_DB
    powers = np.sort(nominal_cn0_dbhz(p, sky) + p.noise_density_dbm_hz)
    k = max(4, powers.size // 2 + 1)
    return float(powers[k - 1]) + SPOOF_CAPTURE_RATIO_DB


def fix_loss_jam_to_noise_dbhz(q: float, params: GnssParams | None = None, sky: tuple = DEFAULT_SKY) -> float:
    """J/N0 [dB-Hz] of a jammer of spectral separation q at which this receiver loses its 3-D fix: the
    fourth-strongest satellite's C/N0 falls below the tracking threshold (effective_cn0_dbhz inverted)."""
    p = params or GnssParams()
    fourth = float(np.sort(nominal_cn0_dbhz(p, sky))[::-1][3])
    loss_db = fourth - p.track_threshold_dbhz
    return 10.0 * math.log10(q * CHIP_RATE * (10.0 ** (loss_db / 10.0) - 1.0))


def fix_loss_radius_m(eirp_dbm: float, q: float, params: GnssParams | None = None, rx_gain_dbi: float = 0.0,
                      sky: tuple = DEFAULT_SKY) -> float:
    """The free-space distance inside which a jammer of eirp_dbm takes this receiver's fix away (what a
    recording draws around it): where its received power reaches fix_loss_jam_to_noise_dbhz + N0."""
    from zuav.models.propagation import GPS_L1_HZ, free_space_path_loss_db

    p = params or GnssParams()
    j_dbm = fix_loss_jam_to_noise_dbhz(q, p, sky) + p.noise_density_dbm_hz
    fspl_1m = float(free_space_path_loss_db(1.0, GPS_L1_HZ))
    return 10.0 ** ((eirp_dbm + rx_gain_dbi - j_dbm - fspl_1m) / 20.0)


def code_noise_m(cn0_dbhz: np.ndarray) -> np.ndarray:
    """DLL thermal pseudorange noise [m] (Kaplan eq. 5.23 with B_n = 1 Hz, d = 0.5, T = 20 ms)."""
    cn0 = 10.0 ** (np.asarray(cn0_dbhz) / 10.0)
    bn, d, t = 1.0, 0.5, 0.02
    chips = np.sqrt(bn * d / (2.0 * cn0) * (1.0 + 2.0 / (t * cn0 * (2.0 - d))))
    return chips * CHIP_LENGTH_M


def effective_cn0_dbhz(cn0_dbhz: np.ndarray, jam_to_noise_dbhz: np.ndarray, q: float) -> np.ndarray:
    """C/N0 under a jammer: C / (N0 + J/(Q R_c)), i.e. C/N0 / (1 + (J/N0) / (Q R_c)).

    jam_to_noise_dbhz is the jammer power over the receiver's noise density, J/N0 [dB-Hz]; it is the
    same for every satellite, so the weakest (low-elevation) satellites are lost first.
    """
    jn0 = 10.0 ** (np.asarray(jam_to_noise_dbhz, float) / 10.0)
    return cn0_dbhz - 10.0 * np.log10(1.0 + jn0 / (q * CHIP_RATE))


def dops(los_enu: np.ndarray, tracked: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """HDOP and VDOP (N,) from line-of-sight unit vectors (S, 3) and tracked masks (N, S)."""
    g = np.concatenate([-los_enu, np.ones((los_enu.shape[0], 1))], axis=1)  # (S, 4)
    w = tracked.astype(float)
    gtg = np.einsum("ns,si,sj->nij", w, g, g)
    ok = tracked.sum(axis=1) >= 4
    gtg[~ok] = np.eye(4)
    q = np.linalg.inv(gtg)
    hdop = np.where(ok, np.sqrt(q[:, 0, 0] + q[:, 1, 1]), np.inf)
    vdop = np.where(ok, np.sqrt(q[:, 2, 2]), np.inf)
    return hdop, vdop


@dataclass
class GnssFix:
    """One epoch of N receivers, as a driver reports it (WGS84, NED velocity)."""

    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    vel_ned: np.ndarray  # (N, 3) m/s
    fix_type: np.ndarray  # 0 none, 2 2D, 3 3D (MAVLink GPS_FIX_TYPE)
    satellites_used: np.ndarray
    eph_m: np.ndarray  # 1-sigma horizontal position accuracy, per axis
    epv_m: np.ndarray
    sacc_m_s: np.ndarray
    hdop: np.ndarray
    vdop: np.ndarray
    cn0_dbhz: np.ndarray  # (N, S) effective C/N0 per satellite in view
    present: np.ndarray  # (N,) a message was delivered
    spoofed: np.ndarray  # (N,) tracking the counterfeit signal (truth for the referee; not a receiver flag)
    jamming_indicator: np.ndarray  # (N,) 0-255, u-blox-like: C/N0 lost to in-band interference
    jamming_state: np.ndarray  # (N,) PX4 SensorGps JAMMING_STATE_*: 1 ok, 2 warning, 3 critical
    time_s: np.ndarray  # (N,) the receiver's time of the fix (sim time; off by a counterfeit's clock offset)


class GnssReceiver:
    name = "gnss"

    def __init__(self, params: GnssParams, noise: NoiseBank, origin: GeodeticOrigin, n: int,
                 faults: FaultState, sky: tuple = DEFAULT_SKY) -> None:
        self.params = params
        self.rate_hz = params.rate_hz
        self.faults = faults
        self.noise = noise  # dim 6: position ENU, velocity ENU
        self.origin = origin
        az = np.radians([s[0] for s in sky])
        el = np.radians([s[1] for s in sky])
        self.los_enu = np.stack([np.cos(el) * np.sin(az), np.cos(el) * np.cos(az), np.sin(el)], axis=1)
        self.cn0_nominal = nominal_cn0_dbhz(params, sky)
        self.tracked = np.ones((n, len(sky)), dtype=bool)
        self.lost_t = np.full((n, len(sky)), -np.inf)  # when each satellite was last lost
        self.sat_power_dbm = self.cn0_nominal + params.noise_density_dbm_hz  # authentic power at the antenna
        self.following = np.zeros(n, dtype=bool)  # the solution is (or is settling onto) the counterfeit's
        self.capture_t = np.full(n, -np.inf)  # when it last began to
        all_tracked = np.ones((1, len(sky)), dtype=bool)
        self.hdop_nominal, self.vdop_nominal = (float(x[0]) for x in dops(self.los_enu, all_tracked))
        self.code_noise_nominal = float(code_noise_m(np.mean(self.cn0_nominal)))
        self._err: np.ndarray | None = None  # the correlated error state (unit variance)
        self._dops_of: tuple | None = None  # (solution, hdop, vdop) of the last epoch
        self._phi: tuple | None = None  # _correlated's coefficients
        # every satellite above the tracking threshold tracked (what an epoch with nothing acting on the
        # receiver keeps), and that epoch's solution while it is so (_steady_epoch)
        self._tracked_full = bool(np.array_equal(self.tracked, self._full_set()))
        self._steady: tuple | None = None

    def _dops(self, solution: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """dops() of the satellites in the solution, kept while the set stays the same (nearly every epoch:
        the sky is fixed). The arrays are read-only: fixes share them."""
        last = self._dops_of
        if last is not None and last[0].shape == solution.shape and np.array_equal(last[0], solution):
            return last[1], last[2]
        hdop, vdop = dops(self.los_enu, solution)
        hdop.flags.writeable = vdop.flags.writeable = False
        self._dops_of = (solution.copy(), hdop, vdop)
        return hdop, vdop

    def _correlated(self, w: np.ndarray) -> np.ndarray:
        """Unit-variance Gauss-Markov errors (N, 6) advanced by one epoch from white draws w; the
        first epoch starts from the stationary distribution."""
        p = self.params
        if p.pos_error_tau_s <= 0.0 and p.vel_error_tau_s <= 0.0:
            return w  # white
        if self._err is None:
            self._err = w.copy()
        else:
            if self._phi is None or self._phi[0] is not p:  # the epoch's decay and the white part's weight
                dt = 1.0 / p.rate_hz
                phi = np.repeat([math.exp(-dt / p.pos_error_tau_s) if p.pos_error_tau_s > 0 else 0.0,
                                 math.exp(-dt / p.vel_error_tau_s) if p.vel_error_tau_s > 0 else 0.0], 3)
                self._phi = (p, phi, np.sqrt(1.0 - phi * phi))
            _, phi, white = self._phi
            self._err = phi * self._err + white * w
        return self._err

    def _full_set(self) -> np.ndarray:
        """(N, S) the satellites an undisturbed receiver tracks: those at or above the tracking threshold."""
        full = self.cn0_nominal >= self.params.track_threshold_dbhz
        return np.broadcast_to(full, self.tracked.shape)

    def _quality(self, solution: np.ndarray, cn0: np.ndarray) -> tuple:
        """What the satellites in the solution (N, S) at C/N0 cn0 give: how many are used, the DOPs, the
        1-sigma horizontal, vertical and velocity errors (the datasheet's, scaled by the DOPs and the code
        noise at their mean C/N0), the fix type and whether it is 3-D."""
        p = self.params
        used = solution.sum(axis=1)
        hdop, vdop = self._dops(solution)
        mean_cn0 = np.where(used > 0, (cn0 * solution).sum(axis=1) / np.maximum(used, 1), 0.0)
        code_factor = code_noise_m(mean_cn0) / self.code_noise_nominal
        sigma_h = p.sigma_h_m * hdop / self.hdop_nominal * code_factor
        sigma_v = p.sigma_v_m * vdop / self.vdop_nominal * code_factor
        sigma_vel = p.sigma_vel_m_s * code_factor
        fix_type = np.where(used >= 4, 3, np.where(used == 3, 2, 0))
        return used, hdop, vdop, sigma_h, sigma_v, sigma_vel, fix_type, fix_type == 3

    def _steady_epoch(self, n: int) -> tuple:
        """What an epoch's solution is when nothing acts on the receiver and it tracks its full set (as it
        did in the epoch before): the nominal C/N0 on every satellite, the full set in the solution, and
        the accuracies, DOPs and fix type that follow. measure() computes them once and reuses them while
        that lasts; they are the same numbers its general path computes (tests/test_sensors.py checks fixes of
        both against each other), as read-only arrays the fixes share."""
        p = self.params
        if self._steady is not None and self._steady[0] is p:
            return self._steady[1]
        cn0 = np.empty((n, self.cn0_nominal.size))
        cn0[:] = self.cn0_nominal
        solution = np.ascontiguousarray(self._full_set())
        used, hdop, vdop, sigma_h, sigma_v, sigma_vel, fix_type, has_fix = self._quality(solution, cn0)
        big = 9999.0
        out = (cn0, used, hdop, vdop, fix_type, np.where(has_fix, sigma_h, 0.0), np.where(has_fix, sigma_v, 0.0),
               np.where(has_fix, sigma_vel, 0.0)[:, None], np.where(has_fix, sigma_h, big),
               np.where(has_fix, sigma_v, big), np.where(has_fix, sigma_vel, big), np.zeros(n, dtype=bool),
               np.zeros(n, dtype=np.int64), np.ones(n, dtype=np.int64))
        for a in out:
            a.flags.writeable = False
        self._steady = (p, out)
        return out

    def measure(self, truth: Truth, effects: Effects) -> GnssFix:
        """One epoch from the true position and velocity and the RF at the antenna."""
        p = self.params
        pos_enu, vel_enu = truth.pos_enu, truth.vel_enu
        n = pos_enu.shape[0]
        if (self._tracked_full and not effects.gnss_spoofed and not effects.gnss_jammed
                and effects.fault("gnss") is None and not self.faults.tracking):
            # nothing acts on it and it tracks its full set: that set again, lost nothing (the general path
            # below gives the same, at a third of the cost for one vehicle)
            (cn0, used, hdop, vdop, fix_type, safe_h, safe_v, safe_vel, eph, epv, sacc, spoofed, jam_ind,
             jam_state) = self._steady_epoch(n)
            if self.following.any():
                self.following[:] = False
            w = self._correlated(self.noise.draw())
            noisy = pos_enu.copy()
            noisy[:, 0] += w[:, 0] * safe_h
            noisy[:, 1] += w[:, 1] * safe_h
            noisy[:, 2] += w[:, 2] * safe_v
            vel = vel_enu + w[:, 3:6] * safe_vel
            lat, lon, alt = self.origin.enu_to_geodetic(noisy)
            return GnssFix(lat_deg=lat, lon_deg=lon, alt_m=alt, vel_ned=enu_to_ned(vel), fix_type=fix_type,
                           satellites_used=used, eph_m=eph, epv_m=epv, sacc_m_s=sacc, hdop=hdop, vdop=vdop,
                           cn0_dbhz=cn0, present=np.ones(n, dtype=bool), spoofed=spoofed, jamming_indicator=jam_ind,
                           jamming_state=jam_state, time_s=truth.t + np.zeros(n))
        cn0 = np.empty((n, self.cn0_nominal.size))
        cn0[:] = self.cn0_nominal
        spoofed = np.zeros(n, dtype=bool)
        excluded = None  # (N, S) channels left out of the solution (the other side's, or unlocked at capture)
        if effects.gnss_spoofed and p.capture != "per-satellite":
            ratio = effects.gnss_spoof_power_dbm - GPS_L1_CA_MIN_POWER_DBM
            spoofed = ratio >= SPOOF_CAPTURE_RATIO_DB
            if spoofed.any():  # the counterfeit solution, at the counterfeit's stronger C/N0
                absolute = (spoofed & effects.gnss_spoof_absolute)[:, None]
                pos_enu = np.where(absolute, effects.gnss_spoof_pos_enu,
                                   pos_enu + np.where(spoofed[:, None], effects.gnss_spoof_pos_offset_enu, 0.0))
                vel_enu = np.where(absolute, effects.gnss_spoof_vel_enu,
                                   vel_enu + np.where(spoofed[:, None], effects.gnss_spoof_vel_offset_enu, 0.0))
                cn0 = np.where(spoofed[:, None], cn0 + ratio[:, None], cn0)
        elif effects.gnss_spoofed:
            p_sp = effects.gnss_spoof_power_dbm
            captured = p_sp[:, None] - self.sat_power_dbm[None, :] >= SPOOF_CAPTURE_RATIO_DB
            count = captured.sum(axis=1)
            takes = (count >= 4) & (2 * count > captured.shape[1])
            self.capture_t = np.where(takes & ~self.following, truth.t, self.capture_t)
            self.following = takes
            settling = takes & (truth.t - self.capture_t < p.capture_transient_s)
            spoofed = takes & ~settling
            cn0 = np.where(captured, (p_sp - p.noise_density_dbm_hz)[:, None], cn0)  # the counterfeit's C/N0
            excluded = np.where(spoofed[:, None], ~captured, captured)
            if spoofed.any():  # the counterfeit solution
                absolute = (spoofed & effects.gnss_spoof_absolute)[:, None]
                pos_enu = np.where(absolute, effects.gnss_spoof_pos_enu,
                                   pos_enu + np.where(spoofed[:, None], effects.gnss_spoof_pos_offset_enu, 0.0))
                vel_enu = np.where(absolute, effects.gnss_spoof_vel_enu,
                                   vel_enu + np.where(spoofed[:, None], effects.gnss_spoof_vel_offset_enu, 0.0))
        elif self.following.any():
            self.following[:] = False
        jam_db = np.zeros(n)
        if effects.gnss_jammed:
            jn0 = effects.gnss_jam_power_dbm[:, None] - p.noise_density_dbm_hz
            jammed = effective_cn0_dbhz(cn0, jn0, p.jammer_q)
            jam_db = (cn0 - jammed)[:, 0]  # the same loss on every satellite
            cn0 = jammed
        recent = truth.t - self.lost_t <= p.reacquire_window_s
        again = cn0 >= np.where(recent, p.reacquire_threshold_dbhz, p.acquire_threshold_dbhz)
        tracked = (cn0 >= p.track_threshold_dbhz) & (self.tracked | again)
        lost = self.tracked & ~tracked
        if lost.any():
            self.lost_t[lost] = truth.t
        self.tracked = tracked
        self._tracked_full = bool(np.array_equal(tracked, self._full_set()))
        solution = tracked if excluded is None else tracked & ~excluded
        used, hdop, vdop, sigma_h, sigma_v, sigma_vel, fix_type, has_fix = self._quality(solution, cn0)
        w = self._correlated(self.noise.draw())
        noisy = pos_enu.copy()
        safe_h = np.where(has_fix, sigma_h, 0.0)
        safe_v = np.where(has_fix, sigma_v, 0.0)
        noisy[:, 0] += w[:, 0] * safe_h
        noisy[:, 1] += w[:, 1] * safe_h
        noisy[:, 2] += w[:, 2] * safe_v
        vel = vel_enu + w[:, 3:6] * np.where(has_fix, sigma_vel, 0.0)[:, None]
        present = np.ones(n, dtype=bool)
        fault = effects.fault("gnss")
        if fault is not None or self.faults.tracking:
            values, present = self.faults.apply(fault, np.concatenate([noisy, vel], axis=1), present)
            noisy, vel = values[:, 0:3], values[:, 3:6]
        lat, lon, alt = self.origin.enu_to_geodetic(noisy)
        big = 9999.0  # what receivers report as accuracy without a fix
        if effects.gnss_spoofed:  # a counterfeit may claim any accuracy
            claim = spoofed & (effects.gnss_spoof_eph_m > 0.0)
            sigma_h = np.where(claim, effects.gnss_spoof_eph_m, sigma_h)
            sigma_v = np.where(claim, 1.5 * effects.gnss_spoof_eph_m, sigma_v)
        return GnssFix(
            lat_deg=np.atleast_1d(lat), lon_deg=np.atleast_1d(lon), alt_m=np.atleast_1d(alt),
            vel_ned=enu_to_ned(vel), fix_type=fix_type, satellites_used=used,
            eph_m=np.where(has_fix, sigma_h, big), epv_m=np.where(has_fix, sigma_v, big),
            sacc_m_s=np.where(has_fix, sigma_vel, big), hdop=hdop, vdop=vdop, cn0_dbhz=cn0,
            present=present,
            spoofed=spoofed,
            jamming_indicator=np.clip(np.round(jam_db * JAM_INDICATOR_PER_DB), 0, 255).astype(np.int64)
            if effects.gnss_jammed else np.zeros(n, dtype=np.int64),
            jamming_state=np.where(jam_db >= JAM_CRITICAL_DB, 3, np.where(jam_db >= JAM_WARNING_DB, 2, 1))
            if effects.gnss_jammed else np.ones(n, dtype=np.int64),
            time_s=truth.t + (np.where(spoofed, effects.gnss_spoof_time_offset_s, 0.0) if effects.gnss_spoofed
                              else np.zeros(n)),
        )

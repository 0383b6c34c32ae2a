"""Attack detectors that ride along with the vehicle: statistics on the EKF's GNSS innovations and on
what the receiver reports. Each raises an alarm (an ``alarm`` event) the first time its statistic
crosses its threshold; the run's metrics report the first alarm per detector.

* ``ekf_gate``: GNSS position rejected by EKF2's 5σ innovation gate (the gate itself as a detector).
* ``ekf_reset``: the filter reset its position onto GNSS after 7 s of rejection.
* ``nis_window``: the normalised innovation squared of GNSS position and velocity, summed over a window
  of W epochs, against the χ² quantile with 6W degrees of freedom at false-alarm probability α
  (Bar-Shalom, Li & Kirubarajan, *Estimation with Applications to Tracking and Navigation*, §5.4).
* ``cusum``: Page's two-sided CUSUM on each horizontal normalised GNSS position and velocity innovation
  (Page, Biometrika 41, 1954): g⁺ = max(0, g⁺ + z − κ), g⁻ = max(0, g⁻ − z − κ), alarm above h. A
  drag-off that the gate lets through leaves a persistent one-signed innovation, which CUSUM sums.
* ``cn0``: the mean C/N0 of the tracked satellites falls well below (jamming) or rises above (a
  stronger counterfeit) its open-sky value.
* ``jamming``: the receiver's own jamming state reaches critical.
* ``imu_vote``: a vehicle with two IMUs found their gyros disagreeing (zuav.models.imu_vote).
* ``gnss_imu``: GNSS velocity against the IMU: between fusions the filter's velocity is the IMU's dead
  reckoning, so the horizontal GNSS velocity innovation is their disagreement; its mean over W epochs
  beyond z·sqrt(S/W) (a mean-shift test; the NIS looks at energy, CUSUM at accumulation).
* ``gnss_time``: the receiver's time against the vehicle's own clock: a jump of more than 1 ms between
  fixes, or a drift of more than 0.1 s from the first fix.
* ``gnss_flow``: GNSS velocity against optical flow: flow × distance is the body-frame horizontal
  velocity; its running mean difference from the GNSS velocity (in the body frame) beyond a bound.
* ``baro_gnss``: the barometer against the height the filter holds (GNSS holds it: EKF2_BARO_NOISE is
  3.5 m against the receiver's ~0.5 m): the running mean of the barometer's innovation beyond a bound.
  A vertical drag-off moves the GNSS height and the filter with it; the barometer stays.
* ``range_gnss``: the rangefinder against the height the filter holds, where the rangefinder reads
  the ground (inside its range and tilt limits) and the filter does not fuse it (above EKF2_RNG_A_HMAX):
  the running mean of the estimated height above the ground minus the measured one beyond a bound. The
  ground is the plane z = 0, or with a terrain where the rangefinder's ray from the estimated pose meets
  it on the vehicle's map (zuav.models.scene.Terrain.ground_seen).

The innovations are those of the filter's sequential update (per axis, S = HPHᵀ + R diagonal), so the
NIS is the sum of per-axis terms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from scipy.special import chdtri  # chi2.ppf(1 - a, k) = chdtri(k, a), without importing scipy.stats (~0.3 s, ~40 MB)

DETECTORS = ("ekf_gate", "ekf_reset", "nis_window", "cusum", "cn0", "jamming", "imu_vote", "gnss_imu", "gnss_flow",
             "gnss_time", "baro_gnss", "range_gnss", "bad_acc_vertical")


@dataclass(frozen=True)
class DetectorParams:
    """Thresholds, windows and allowances. "calibrated": set by ``zuav calibrate
    campaigns/calibrate-nominal.toml --target-per-hour 0.1`` (1620 nominal flights, 67.5 flight-hours of
    the default vehicle, each flight its own seed: ekf = "px4", the default sensors (GNSS errors correlated
    as PX4 sensor_gps_sim's); wind 0-8 m/s x Dryden
    turbulence none to moderate x three missions) for at most 0.1 false alarms per flight-hour on those; measured
    out of sample in docs/architecture.md. Detectors whose statistic does not vary on nominal flights
    (C/N0) keep values set by assumption [D]. The thresholds are those of that configuration: a vehicle
    with ekf = "matched" or other sensors needs its own calibration."""

    nis_window: int = 10  # [D] GNSS epochs (1 s at 10 Hz)
    nis_alpha: float = 1e-4  # [D] false-alarm probability per window
    # the windowed NIS threshold itself; None: the chi^2 quantile at nis_alpha with 6 W degrees of freedom
    # (which assumes a consistent filter and white innovations)
    nis_threshold: float | None = 102.0  # calibrated (below); the chi^2 quantile 109.5 by assumption before
    cusum_kappa: float = 0.5  # [D] allowance: half the smallest mean shift (1σ) worth detecting (Page 1954)
    cusum_h: float = 18.1  # calibrated (below); 40 by assumption before
    cn0_drop_db: float = 6.0  # [D] mean C/N0 this far below open sky: interference (a quarter of the SNR)
    cn0_rise_db: float = 3.0  # [D] this far above: a counterfeit stronger than the sky (authentic power is bounded)
    gnss_imu_z: float = 2.42  # calibrated (below): the mean velocity innovation in standard errors; 4 by assumption before
    gnss_flow_tau_s: float = 2.0  # [D] running mean of the GNSS-flow velocity difference
    gnss_flow_bound_m_s: float = 0.142  # calibrated (below); 0.3 by assumption before
    gnss_fresh_s: float = 0.3  # a GNSS velocity older than this is not compared with flow
    baro_gnss_tau_s: float = 2.0  # [D] running mean of the barometer's innovation (as gnss_flow_tau_s)
    baro_gnss_bound_m: float = 0.907  # calibrated (below)
    range_gnss_tau_s: float = 2.0  # [D] running mean of the rangefinder's height residual (as baro_gnss_tau_s)
    range_gnss_bound_m: float = 0.595  # calibrated (below)
    time_jump_s: float = 1e-3  # [D] GNSS time against the local clock between fixes (a TCXO drifts ~1e-6 s/s)
    time_drift_s: float = 0.1  # [D] ... and since the first fix


# The statistics recorded for ROCs: each detector's test statistic, the larger the more suspicious, so a
# threshold sweep over them gives the detector at every setting (nis_window: the windowed NIS; cusum: the
# largest CUSUM; gnss_imu: the mean velocity innovation in standard errors; cn0_drop / cn0_rise: the mean
# C/N0 below / above open sky, dB; gnss_flow: the flow-GNSS velocity difference, m/s)
STATISTICS = ("nis_window", "cusum", "gnss_imu", "cn0_drop", "cn0_rise", "gnss_flow", "baro_gnss", "range_gnss")
# statistic -> the DetectorParams field that is its threshold
THRESHOLDS = {"nis_window": "nis_threshold", "cusum": "cusum_h", "gnss_imu": "gnss_imu_z", "cn0_drop": "cn0_drop_db",
              "cn0_rise": "cn0_rise_db", "gnss_flow": "gnss_flow_bound_m_s", "baro_gnss": "baro_gnss_bound_m",
              "range_gnss": "range_gnss_bound_m"}
_C_BARO = 6  # the barometer's column of the filter's innovations (zuav.models.estimator.C_BARO; a test keeps them equal)
ENVELOPE_STEP = 0.01  # [D] a running maximum is recorded when it grows by 1 % (a crossing of a threshold
                      # between two recorded values is dated to the later one)


@numba.njit(cache=True)
def _update_statistic(t, value, live, attack_start, latest, top, top_before, env_top, grew):
    """One statistic of every vehicle (Statistics.update): its latest value where live, its maxima, and
    which vehicles' running maximum after their first attack grew by ENVELOPE_STEP (``grew``; returns
    how many). Each vehicle on its own, as the numpy expression it replaces."""
    count = 0
    for i in range(value.shape[0]):
        grew[i] = False
        if not live[i]:
            continue
        v = value[i]
        latest[i] = v
        if not math.isnan(top[i]) and (math.isnan(v) or v > top[i]):  # np.maximum: NaN wins
            top[i] = v
        if t < attack_start[i]:
            if not math.isnan(top_before[i]) and (math.isnan(v) or v > top_before[i]):
                top_before[i] = v
        elif math.isfinite(v):
            e = env_top[i]
            if not math.isfinite(e) or v > e + ENVELOPE_STEP * abs(e):
                grew[i] = True
                count += 1
    return count


@numba.njit(cache=True)
def _fix_checks(t, present, fix_type, vel_ned, cn0, time_s, jamming_state, nominal, drop_db, rise_db, jump_s, drift_s,
                gnss_vel, gnss_t, clock, clock0, mean, drop, d, flags):
    """Detectors.update_gnss on the receiver's report: the last GNSS velocity (ENU) and its time, the mean
    C/N0 over every channel in view (added in order) and its drop below open sky, GNSS time against the
    local clock. flags columns 0-3: C/N0 low, C/N0 high, jamming critical, GNSS time off; returns the
    bitmask of columns some vehicle set."""
    raised = 0
    s = cn0.shape[1]
    for v in range(present.shape[0]):
        fresh = present[v] and fix_type[v] >= 3
        if fresh:
            gnss_vel[v, 0], gnss_vel[v, 1], gnss_vel[v, 2] = vel_ned[v, 1], vel_ned[v, 0], -vel_ned[v, 2]
            gnss_t[v] = t
        acc = cn0[v, 0]
        for c in range(1, s):
            acc += cn0[v, c]
        mean[v] = acc / s
        drop[v] = nominal - mean[v]
        flags[v, 0] = present[v] and drop[v] >= drop_db
        flags[v, 1] = present[v] and -drop[v] >= rise_db
        flags[v, 2] = present[v] and jamming_state[v] >= 3
        d[v] = time_s[v] - t if fresh else np.nan
        if math.isnan(clock0[v]):
            clock0[v] = d[v]
        flags[v, 3] = fresh and (abs(d[v] - clock[v]) > jump_s or abs(d[v] - clock0[v]) > drift_s)
        if fresh:
            clock[v] = d[v]
        for j in range(4):
            if flags[v, j]:
                raised |= 1 << j
    return raised


@numba.njit(cache=True)
def _innovation_checks(live, innov, innov_var, accepted, resets_now, resets, nis_buf, nis_count, nis_sum, nis_epochs,
                       vinn, vvar, nis_threshold, imu_z, cusum_pos, cusum_neg, kappa, cusum_h,
                       nis, mean_v, bound, gnss_imu, cusum, flags):
    """Detectors.update_gnss on the filter's GNSS innovations (columns 0-5: position, velocity): the
    windowed NIS, the mean velocity innovation against its standard error, Page's CUSUM; every sum added
    in order. flags columns 0-4: gate rejection, position reset, NIS, GNSS-IMU, CUSUM; returns the bitmask
    of columns some vehicle set."""
    raised = 0
    w = nis_buf.shape[0]
    cols = (0, 1, 3, 4)
    for v in range(live.shape[0]):
        for j in range(5):
            flags[v, j] = False
        flags[v, 1] = resets_now[v] != resets[v]
        resets[v] = resets_now[v]
        if live[v]:
            flags[v, 0] = not accepted[v, 0]
            slot = nis_count[v] % w
            acc = 0.0
            for c in range(6):
                var = max(innov_var[v, c], 1e-12)
                z2 = innov[v, c] * innov[v, c] / var
                acc = z2 if c == 0 else acc + z2
            nis_buf[slot, v] = acc
            nis_sum[v] += acc
            nis_epochs[v] += 1
            for a in range(2):
                vinn[slot, v, a] = innov[v, 3 + a]
                vvar[slot, v, a] = max(innov_var[v, 3 + a], 1e-12)
            nis_count[v] += 1
        full = nis_count[v] >= w
        acc = nis_buf[0, v]
        for r in range(1, w):
            acc += nis_buf[r, v]
        nis[v] = acc if full else 0.0
        flags[v, 2] = live[v] and full and nis[v] > nis_threshold
        worst = -np.inf
        beyond = False
        for a in range(2):
            m, q = vinn[0, v, a], vvar[0, v, a]
            for r in range(1, w):
                m += vinn[r, v, a]
                q += vvar[r, v, a]
            m /= w
            se = math.sqrt(q / w / w)  # the standard error of the mean over the window
            mean_v[v, a] = m
            bound[v, a] = imu_z * se
            ratio = abs(m) / se
            worst = ratio if (math.isnan(ratio) or ratio > worst) and not math.isnan(worst) else worst
            beyond = beyond or abs(m) > bound[v, a]
        gnss_imu[v] = worst
        flags[v, 3] = live[v] and full and beyond
        top = -np.inf
        for j in range(4):
            c = cols[j]
            if live[v]:
                z = innov[v, c] / math.sqrt(max(innov_var[v, c], 1e-12))
                x = cusum_pos[v, j] + z - kappa
                cusum_pos[v, j] = 0.0 if x < 0.0 else x
                x = cusum_neg[v, j] - z - kappa
                cusum_neg[v, j] = 0.0 if x < 0.0 else x
            g = cusum_pos[v, j] if (math.isnan(cusum_pos[v, j]) or cusum_pos[v, j] > cusum_neg[v, j]) else cusum_neg[v, j]
            top = g if (math.isnan(g) or g > top) and not math.isnan(top) else top
        cusum[v] = top
        flags[v, 4] = live[v] and top > cusum_h
        for j in range(5):
            if flags[v, j]:
                raised |= 1 << j
    return raised


@numba.njit(cache=True)
def _beyond(t, live, off, bound, flags, attack_start, latest, top, top_before, env_top, grew):
    """The alarm column 0 of ``flags`` where live and off beyond bound, and the statistic's update
    (_update_statistic). Returns bit 0: an alarm; bit 1: an envelope grew."""
    raised = 0
    for v in range(off.shape[0]):
        flags[v, 0] = live[v] and off[v] > bound
        if flags[v, 0]:
            raised = 1
    if _update_statistic(t, off, live, attack_start, latest, top, top_before, env_top, grew):
        raised |= 2
    return raised


@numba.njit(cache=True)
def _residual_statistic(t, live, residual, off, bound, flags, attack_start, latest, top, top_before, env_top, grew):
    """off = |residual|, then _beyond."""
    for v in range(off.shape[0]):
        off[v] = abs(residual[v])
    return _beyond(t, live, off, bound, flags, attack_start, latest, top, top_before, env_top, grew)


@numba.njit(cache=True)
def _residual_check(t, used, initialised, x, k, residual, off, bound, flags, attack_start, latest, top, top_before,
                    env_top, grew):
    """Detectors.update_baro: the running mean r += k (x - r) of the vehicles that are live (used and
    initialised); nothing at all when none is."""
    n = off.shape[0]
    live = np.empty(n, dtype=np.bool_)
    anyone = False
    for v in range(n):
        live[v] = used[v] and initialised[v]
        anyone = anyone or live[v]
    if not anyone:
        return 0
    for v in range(n):
        if live[v]:
            residual[v] = residual[v] + k * (x[v] - residual[v])
    return _residual_statistic(t, live, residual, off, bound, flags, attack_start, latest, top, top_before, env_top,
                               grew)


@numba.njit(cache=True)
def _range_check(t, valid, initialised, distance, rot, pos, has_ground, ground, max_height, k, residual, off, bound,
                 flags, attack_start, latest, top, top_before, env_top, grew):
    """Detectors.update_range: height = distance R[2, 2], above = z (- ground), live where valid,
    initialised and above max_height; r += k ((above - height) - r)."""
    n = off.shape[0]
    live = np.empty(n, dtype=np.bool_)
    anyone = False
    for v in range(n):
        above = pos[v, 2] - ground[v] if has_ground else pos[v, 2]
        live[v] = valid[v] and initialised[v] and above > max_height
        if live[v]:
            anyone = True
            height = distance[v] * rot[v, 2, 2]
            residual[v] = residual[v] + k * ((above - height) - residual[v])
    if not anyone:
        return 0
    return _residual_statistic(t, live, residual, off, bound, flags, attack_start, latest, top, top_before, env_top,
                               grew)


@numba.njit(cache=True)
def _flow_check(t, used, gnss_t, fresh_s, flow, distance, rot, gnss_vel, k, residual, off, bound, flags,
                attack_start, latest, top, top_before, env_top, grew):
    """Detectors.update_flow: live where used and the last GNSS velocity is fresh; the body-frame GNSS
    velocity Rᵀ v (its x and y), r += k ((flow d - v_body) - r) per axis, off = |r|."""
    n = off.shape[0]
    live = np.empty(n, dtype=np.bool_)
    anyone = False
    for v in range(n):
        live[v] = used[v] and t - gnss_t[v] <= fresh_s
        anyone = anyone or live[v]
    if not anyone:
        return 0
    for v in range(n):
        if live[v]:
            for a in range(2):
                vb = rot[v, 0, a] * gnss_vel[v, 0] + rot[v, 1, a] * gnss_vel[v, 1] + rot[v, 2, a] * gnss_vel[v, 2]
                residual[v, a] = residual[v, a] + k * ((flow[v, a] * distance[v] - vb) - residual[v, a])
        off[v] = math.sqrt(residual[v, 0] * residual[v, 0] + residual[v, 1] * residual[v, 1])
    return _beyond(t, live, off, bound, flags, attack_start, latest, top, top_before, env_top, grew)


class Statistics:
    """Per vehicle and statistic: its largest value before the vehicle's first attack and over the run,
    and after the attack began, the envelope of its running maximum as [[t, value], ...] (when it first
    crossed any threshold); and its latest value (``value``, NaN until it has one), for time series and
    the bus."""

    def __init__(self, n: int) -> None:
        m = len(STATISTICS)
        # one row per statistic (the dicts hold views of the rows)
        self._value, self._max = np.full((m, n), np.nan), np.full((m, n), -np.inf)
        self._max_before, self._top = np.full((m, n), -np.inf), np.full((m, n), -np.inf)
        self._row = {s: j for j, s in enumerate(STATISTICS)}
        self.value = {s: self._value[j] for j, s in enumerate(STATISTICS)}
        self.max = {s: self._max[j] for j, s in enumerate(STATISTICS)}
        self.max_before = {s: self._max_before[j] for j, s in enumerate(STATISTICS)}
        self._env_max = {s: self._top[j] for j, s in enumerate(STATISTICS)}
        self.envelope = {s: [[] for _ in range(n)] for s in STATISTICS}
        self._grew = np.zeros(n, dtype=np.bool_)

    def update(self, name: str, t: float, value: np.ndarray, live: np.ndarray, attack_start: np.ndarray) -> None:
        j = self._row[name]
        value = np.asarray(value, dtype=np.float64)
        grew = self._grew
        if _update_statistic(t, value, np.asarray(live, dtype=np.bool_), attack_start, self._value[j], self._max[j],
                             self._max_before[j], self._top[j], grew):
            self.grown(name, t, value)

    def rows(self, name: str) -> tuple:
        """The kernel's view of one statistic: its latest value, maximum, maximum before the attack, envelope
        top (rows of the 2-D arrays) and the shared grew mask (_update_statistic's arguments)."""
        j = self._row[name]
        return self._value[j], self._max[j], self._max_before[j], self._top[j], self._grew

    def grown(self, name: str, t: float, value: np.ndarray) -> None:
        """The vehicles whose running maximum after their first attack grew (``_grew``, from the kernel):
        a point of their envelope."""
        top = self._top[self._row[name]]
        for i in np.flatnonzero(self._grew):
            self.envelope[name][i].append([round(t, 6), float(value[i])])
            top[i] = value[i]

    def summary(self, i: int) -> dict:
        out = {}
        for s in STATISTICS:
            m = float(self.max[s][i])
            if not np.isfinite(m):
                continue
            b = float(self.max_before[s][i])
            out[s] = {"max": m, "max_before_attack": b if np.isfinite(b) else None,
                      "envelope": list(self.envelope[s][i])}
        return out


class Detectors:
    def __init__(self, n: int, params: DetectorParams = DetectorParams(), nominal_cn0_dbhz: float = 0.0) -> None:
        self.params = params
        self.n = n
        self.nominal_cn0 = nominal_cn0_dbhz
        w = params.nis_window
        self.nis_threshold = (float(params.nis_threshold) if params.nis_threshold is not None
                              else float(chdtri(6 * w, params.nis_alpha)))
        self._nis = np.zeros((w, n))
        self._nis_count = np.zeros(n, dtype=np.int64)
        self.cusum_pos = np.zeros((n, 4))
        self.cusum_neg = np.zeros((n, 4))
        self.nis = np.zeros(n)  # the last windowed NIS (for plots)
        self.cusum = np.zeros(n)  # the largest CUSUM statistic (for plots)
        self.first_alarm = {d: np.full(n, np.nan) for d in DETECTORS}
        # the first alarm at or after each vehicle's first attack (set by the runtime), for time to detect
        self.attack_start = np.full(n, np.inf)
        self.first_alarm_after = {d: np.full(n, np.nan) for d in DETECTORS}
        self._resets = np.zeros(n, dtype=np.int64)
        self._vinn = np.zeros((w, n, 2))  # horizontal GNSS velocity innovations and their variances
        self._vvar = np.ones((w, n, 2))
        self._gnss_vel = np.zeros((n, 3))  # the last GNSS velocity (ENU) and when it came
        self._gnss_t = np.full(n, -np.inf)
        self.flow_residual = np.zeros((n, 2))  # running mean of flow-implied minus GNSS body velocity
        self.baro_residual = np.zeros(n)  # running mean of the barometer's innovation [m]
        self.range_residual = np.zeros(n)  # running mean of estimated minus measured height above ground [m]
        self._clock = np.full(n, np.nan)  # GNSS time minus local time: at the last fix and the first
        self._clock0 = np.full(n, np.nan)
        self.new_alarms: list[tuple[int, str, str]] = []  # (vehicle index, detector, detail) since last read
        self.stats = Statistics(n)
        self.nis_sum = np.zeros(n)  # the GNSS NIS (6 axes) summed over every epoch, for its mean
        self.nis_epochs = np.zeros(n, dtype=np.int64)
        self._flags = np.zeros((n, 8), dtype=np.bool_)  # per vehicle, the alarms a kernel found (Detectors._raise)
        self._zero = np.zeros(n)  # the ground's height where no terrain is given

    def alarm(self, mask: np.ndarray, name: str, t: float, detail) -> None:
        """Raise detector ``name`` for the vehicles in mask (once each; again after their first attack)."""
        self._alarm(mask, name, t, detail)

    def _alarm(self, mask: np.ndarray, name: str, t: float, detail) -> None:
        if not mask.any():
            return
        fresh = mask & np.isnan(self.first_alarm[name])
        after = mask & (t >= self.attack_start) & np.isnan(self.first_alarm_after[name])
        self.first_alarm_after[name][after] = t
        for i in np.flatnonzero(fresh | after):
            if fresh[i]:
                self.first_alarm[name][i] = t
            self.new_alarms.append((int(i), name, detail(i) if callable(detail) else detail))

    def detected(self) -> np.ndarray:
        """(N,) vehicles with an alarm at or after their first attack."""
        out = np.zeros(self.n, dtype=bool)
        for a in self.first_alarm_after.values():
            out |= ~np.isnan(a)
        return out

    def detection_time(self, i: int) -> float | None:
        """The first alarm of any detector at or after vehicle i's first attack (None: none)."""
        times = [float(a[i]) for a in self.first_alarm_after.values() if not np.isnan(a[i])]
        return min(times) if times else None

    def update_gnss(self, t: float, ekf, fix, used: np.ndarray) -> None:
        """After the EKF fused a GNSS epoch: ``used`` (N,) the vehicles whose epoch had a 3D fix. The
        arithmetic is in two kernels (_fix_checks, _innovation_checks); they return which alarms some
        vehicle raised, in the order raised here."""
        p = self.params
        live = used & ekf.initialised
        flags = self._flags
        if fix is not None:
            mean, drop, d = np.empty(self.n), np.empty(self.n), np.empty(self.n)
            raised = _fix_checks(t, fix.present, fix.fix_type, fix.vel_ned, fix.cn0_dbhz, fix.time_s, fix.jamming_state,
                                 self.nominal_cn0, p.cn0_drop_db, p.cn0_rise_db, p.time_jump_s, p.time_drift_s,
                                 self._gnss_vel, self._gnss_t, self._clock, self._clock0, mean, drop, d, flags)
            self.stats.update("cn0_drop", t, drop, fix.present, self.attack_start)
            self.stats.update("cn0_rise", t, -drop, fix.present, self.attack_start)
            if raised:
                self._raise(raised, t, (
                    ("cn0", lambda i: f"mean C/N0 {mean[i]:.1f} dB-Hz, {drop[i]:.1f} dB below open sky"),
                    ("cn0", lambda i: f"mean C/N0 {mean[i]:.1f} dB-Hz, {-drop[i]:.1f} dB above open sky"),
                    ("jamming", "receiver jamming state critical"),
                    ("gnss_time", lambda i: f"GNSS time {d[i]:+.4f} s off the local clock")))
        if not live.any():
            return
        nis, cusum, gnss_imu = np.empty(self.n), np.empty(self.n), np.empty(self.n)
        mean_v, bound = np.empty((self.n, 2)), np.empty((self.n, 2))
        raised = _innovation_checks(live, ekf.innov, ekf.innov_var, ekf.accepted, ekf.gnss_pos_resets, self._resets,
                                    self._nis, self._nis_count, self.nis_sum, self.nis_epochs, self._vinn, self._vvar,
                                    self.nis_threshold, p.gnss_imu_z, self.cusum_pos, self.cusum_neg, p.cusum_kappa,
                                    p.cusum_h, nis, mean_v, bound, gnss_imu, cusum, flags)
        self.nis, self.cusum = nis, cusum
        full = self._nis_count >= p.nis_window
        self.stats.update("nis_window", t, nis, live & full, self.attack_start)
        self.stats.update("gnss_imu", t, gnss_imu, live & full, self.attack_start)
        self.stats.update("cusum", t, cusum, live, self.attack_start)
        if raised:
            self._raise(raised, t, (
                ("ekf_gate", lambda i: f"GNSS position rejected (test ratio {ekf.test_ratio[i, 0:3].max():.1f})"),
                ("ekf_reset", "position reset to GNSS after 7 s of rejection"),
                ("nis_window", lambda i: f"windowed NIS {nis[i]:.0f} > {self.nis_threshold:.0f}"),
                ("gnss_imu", lambda i: f"mean GNSS velocity innovation {np.round(mean_v[i], 2).tolist()} m/s beyond "
                                       f"{np.round(bound[i], 2).tolist()}"),
                ("cusum", lambda i: f"CUSUM {cusum[i]:.0f} > {p.cusum_h:g}")))

    def _raise(self, raised: int, t: float, alarms) -> None:
        """The alarms of a kernel's bitmask (bit j: column j of self._flags has a vehicle), in order."""
        for j, (name, detail) in enumerate(alarms):
            if raised & (1 << j):
                self._alarm(self._flags[:, j].copy(), name, t, detail)

    def update_flow(self, t: float, dt: float, flow, distance: np.ndarray, used: np.ndarray, rot: np.ndarray) -> None:
        """After a flow sample the filter could use (``used`` (N,)): compare it with the last GNSS velocity
        (flow × distance against the GNSS velocity turned into the body frame; _flow_check)."""
        p = self.params
        off = np.empty(self.n)
        out = _flow_check(t, used, self._gnss_t, p.gnss_fresh_s, flow.flow_rad_s, distance, rot, self._gnss_vel,
                          min(dt / p.gnss_flow_tau_s, 1.0), self.flow_residual, off, p.gnss_flow_bound_m_s, self._flags,
                          self.attack_start, *self.stats.rows("gnss_flow"))
        self.residual_done(out, "gnss_flow", t, off)

    def update_baro(self, t: float, dt: float, ekf, used: np.ndarray) -> None:
        """After the filter fused a barometer sample (``used`` (N,) the vehicles that had one): the running
        mean of its innovation (_residual_check)."""
        p = self.params
        off = np.empty(self.n)
        out = _residual_check(t, used, ekf.initialised, ekf.innov[:, _C_BARO], min(dt / p.baro_gnss_tau_s, 1.0),
                              self.baro_residual, off, p.baro_gnss_bound_m, self._flags, self.attack_start,
                              *self.stats.rows("baro_gnss"))
        self.residual_done(out, "baro_gnss", t, off)

    def update_range(self, t: float, dt: float, ekf, distance: np.ndarray, valid: np.ndarray, max_height_m: float,
                     ground: np.ndarray | None = None) -> None:
        """After a rangefinder sample: ``valid`` (N,) the vehicles whose reading is inside the sensor's
        limits; compared only above ``max_height_m`` (EKF2_RNG_A_HMAX), where the filter does not fuse it.
        ground (N,): the terrain's height under the estimate on the vehicle's map (None: z = 0). The
        height is the distance along the body -z axis turned to the vertical by the estimated tilt
        (_range_check)."""
        p = self.params
        off = np.empty(self.n)
        out = _range_check(t, valid, ekf.initialised, distance, ekf.rot, ekf.pos, ground is not None,
                           self._zero if ground is None else ground, float(max_height_m),
                           min(dt / p.range_gnss_tau_s, 1.0), self.range_residual, off, p.range_gnss_bound_m,
                           self._flags, self.attack_start, *self.stats.rows("range_gnss"))
        self.residual_done(out, "range_gnss", t, off)

    def residual_done(self, out: int, name: str, t: float, off: np.ndarray) -> None:
        """After the residual kernel of baro_gnss, range_gnss or gnss_flow (here or in
        zuav.runtime.stack_kernels.sensor_step): bit 1 of ``out``, some vehicle's envelope grew
        (Statistics.grown); bit 0, some vehicle crossed the bound (column 0 of self._flags)."""
        if out & 2:
            self.stats.grown(name, t, off)
        if out & 1:
            if name == "baro_gnss":
                detail = lambda i: f"barometer {self.baro_residual[i]:+.1f} m off the height GNSS holds"  # noqa: E731
            elif name == "range_gnss":
                detail = lambda i: (  # noqa: E731
                    f"estimated height {self.range_residual[i]:+.1f} m off the rangefinder's")
            else:
                detail = lambda i: f"flow and GNSS velocities differ by {off[i]:.2f} m/s"  # noqa: E731
            self._alarm(self._flags[:, 0].copy(), name, t, detail)

    def thresholds(self) -> dict[str, float]:
        """Each statistic's threshold (STATISTICS order)."""
        out = {s: float(getattr(self.params, f)) for s, f in THRESHOLDS.items()}
        out["nis_window"] = self.nis_threshold
        return out

    def take_alarms(self) -> list[tuple[int, str, str]]:
        out, self.new_alarms = self.new_alarms, []
        return out

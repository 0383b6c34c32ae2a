"""Onboard state estimator: an error-state EKF fusing IMU, GNSS, barometer, magnetometer, flow, range.

The nominal state (position, velocity in ENU, attitude, gyro and accelerometer biases) is propagated
with the IMU; a 15-state error covariance is predicted with the linearised strapdown equations and
corrected by sequential scalar fusions. Each fusion has PX4 EKF2's innovation test: the test ratio is
innov^2 / (gate^2 * innov_var) and a measurement is rejected when it exceeds 1; the gates and noise
floors are PX4's defaults (PX4-Autopilot src/modules/ekf2/params_*.yaml, ../shared/reference/
attacks-remoteid.md §1.3). When GNSS position (velocity) has been rejected for 7 s, the filter resets
to the GNSS measurement as EKF2 does (reset_timeout_max = 7e6 us), which is what lets an overt spoofer
capture the vehicle after a jump.

PX4's vertical-acceleration health check runs after the fusions of each step (`check_vertical_accel`,
after EKF2's checkVerticalAccelerationHealth and isHeightResetRequired, height_control.cpp and
ekf_helper.cpp): each height or vertical-velocity source's innovation ratio innov / sqrt(innov_var) is
tested one-sided (positive: the inertial solution believes it is lower than measured, "falling") against
vert_innov_test_lim = 3 and vert_innov_test_min = 1. One source over the limit is a medium likelihood, two
sources of different kinds (pressure, GNSS, ground) over the limit and the minimum a high one; a high
likelihood, or a medium one while the accelerometer clips, declares bad_acc_vertical, which holds for
BADACC_PROBATION = 10 s after the last bad step. While it is declared (or an axis clipped) the prediction
takes the accelerometer noise as BADACC_BIAS_PNOISE = 4.9 m/s^2; when it has been bad for
bad_acc_reset_delay_us = 0.5 s, or no height was fused for hgt_fusion_timeout_max = 5 s, the height (and
the vertical velocity) is reset to the height source.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from zuav.models import ekf_kernels as k
from zuav.models.frames import euler_to_rotation, rotation_to_euler, wrap_pi

# Columns of the innovation arrays
INNOVATION_NAMES = (
    "gnss_pos_e", "gnss_pos_n", "gnss_pos_u", "gnss_vel_e", "gnss_vel_n", "gnss_vel_u",
    "baro_hgt", "mag_x", "mag_y", "mag_z", "range_hgt", "flow_x", "flow_y",
)
# The error state, in the covariance's order
ERROR_STATE_NAMES = ("pos_e", "pos_n", "pos_u", "vel_e", "vel_n", "vel_u", "att_e", "att_n", "att_u",
                     "gyro_bias_x", "gyro_bias_y", "gyro_bias_z", "accel_bias_x", "accel_bias_y", "accel_bias_z")
C_GNSS_POS, C_GNSS_VEL, C_BARO, C_MAG, C_RANGE, C_FLOW = 0, 3, 6, 7, 10, 11
N_INNOV = len(INNOVATION_NAMES)


@dataclass(frozen=True)
class EkfParams:
    gyro_noise: float = 0.015  # rad/s, EKF2_GYR_NOISE
    accel_noise: float = 0.35  # m/s^2, EKF2_ACC_NOISE
    gyro_bias_noise: float = 0.001  # rad/s^2, EKF2_GYR_B_NOISE
    accel_bias_noise: float = 0.003  # m/s^3, EKF2_ACC_B_NOISE
    gps_pos_noise: float = 0.5  # m, EKF2_GPS_P_NOISE (floor on the receiver's eph)
    gps_vel_noise: float = 0.3  # m/s, EKF2_GPS_V_NOISE (floor on sacc)
    gps_vel_vert_scale: float = 1.5  # EKF2 inflates the vertical GNSS velocity sigma by 1.5
    # Receiver errors are correlated in time; fusing them as white noise needs the sigmas inflated by
    # sqrt((1 + phi) / (1 - phi)), the long-run variance of a first-order Gauss-Markov sequence with
    # epoch-to-epoch correlation phi. 1.0 (no inflation) is EKF2's behaviour.
    gps_pos_correlation_inflation: float = 1.0
    gps_vel_correlation_inflation: float = 1.0
    gps_pos_gate: float = 5.0  # SD, EKF2_GPS_P_GATE
    gps_vel_gate: float = 5.0  # SD, EKF2_GPS_V_GATE
    baro_noise: float = 3.5  # m, EKF2_BARO_NOISE
    baro_gate: float = 5.0  # SD, EKF2_BARO_GATE
    mag_noise: float = 5.0e-6  # T per axis, EKF2_MAG_NOISE (0.05 gauss)
    mag_gate: float = 3.0  # SD, EKF2_MAG_GATE
    range_noise: float = 0.1  # m, EKF2_RNG_NOISE
    range_gate: float = 5.0  # SD, EKF2_RNG_GATE
    range_max_height: float = 5.0  # m, EKF2_RNG_A_HMAX: range aiding only below this height
    flow_noise: float = 0.15  # rad/s, EKF2_OF_N_MIN
    flow_gate: float = 3.0  # SD, EKF2_OF_GATE
    reset_timeout_s: float = 7.0  # s, EKF2 reset_timeout_max (hard-coded 7e6 us)
    # s, EKF2_NOAID_TOUT (5e6 us): without a fusion that bounds the velocity drift (GNSS position or
    # velocity, optical flow) for this long, the horizontal solution is reported invalid
    noaid_timeout_s: float = 5.0
    # vertical-acceleration health (EKF2 common.h parameters, height_control.cpp)
    vert_innov_test_lim: float = 3.0  # SD, vert_innov_test_lim
    vert_innov_test_min: float = 1.0  # SD, vert_innov_test_min
    bad_acc_probation_s: float = 10.0  # s, BADACC_PROBATION (10e6 us)
    bad_acc_accel_noise: float = 4.9  # m/s^2, BADACC_BIAS_PNOISE: the accelerometer noise while bad or clipping
    bad_acc_reset_delay_s: float = 0.5  # s, bad_acc_reset_delay_us (500000)
    hgt_fusion_timeout_s: float = 5.0  # s, hgt_fusion_timeout_max (5e6 us)
    filter_period_s: float = 0.01  # s, EKF2_PREDICT_US: the noises above are per-prediction sigmas at this period
    init_tilt_sigma: float = 0.1  # rad, EKF2_ANGERR_INIT
    init_gyro_bias_sigma: float = 0.1  # rad/s, EKF2_GBIAS_INIT
    init_accel_bias_sigma: float = 0.2  # m/s^2, EKF2_ABIAS_INIT
    init_vel_sigma: float = 0.5  # m/s [D]
    gravity: float = 9.80665

    @staticmethod
    def matched(imu, gnss, mag, rangefinder, flow) -> "EkfParams":
        """The noises equal to the simulated sensors' (a consistent filter), where PX4's defaults are
        deliberately conservative floors; the gates stay PX4's. ``imu`` ... ``flow`` are the sensor
        models' parameters (zuav.models.sensors). The receiver's epoch-to-epoch error correlation phi
        (PX4 sensor_gps_sim's Gauss-Markov, when the scenario has it) is fused as white noise with its
        sigma inflated by sqrt((1 + phi) / (1 - phi)), the long-run variance of that sequence. The
        barometer keeps PX4's 3.5 m: it absorbs the barometer's offset and drift, which the filter does
        not model. Validated: ANEES of every error-state block inside the chi^2 band over 24 runs
        parked, hovering, flying and in turbulence (tests/test_estimator.py)."""
        period = EkfParams.filter_period_s  # the EKF's noises are per-prediction sigmas at its period

        def inflation(tau: float) -> float:
            phi = math.exp(-1.0 / gnss.rate_hz / tau) if tau > 0 else 0.0
            return math.sqrt((1 + phi) / (1 - phi))

        return EkfParams(
            gyro_noise=imu.gyro_noise_density / math.sqrt(period),
            accel_noise=imu.accel_noise_density / math.sqrt(period),
            gyro_bias_noise=imu.gyro_random_walk / math.sqrt(period),
            accel_bias_noise=imu.accel_random_walk / math.sqrt(period),
            gps_pos_noise=0.0, gps_vel_noise=0.0, gps_vel_vert_scale=1.0,  # the receiver's own eph / sacc
            gps_pos_correlation_inflation=inflation(gnss.pos_error_tau_s),
            gps_vel_correlation_inflation=inflation(gnss.vel_error_tau_s),
            mag_noise=float(max(mag.noise_t)), range_noise=rangefinder.noise_m, flow_noise=flow.noise_rad_s,
            init_gyro_bias_sigma=imu.gyro_turn_on_bias_sigma, init_accel_bias_sigma=imu.accel_turn_on_bias_sigma,
            init_tilt_sigma=0.001, init_vel_sigma=0.1,  # [D] levelled at rest: the alignment's own terms dominate
        )


# the fields that may differ between the vehicles of one filter (each vehicle's "px4" or "matched"
# noises); the gates, periods and timeouts are one for all
NOISE_FIELDS = ("gyro_noise", "accel_noise", "gyro_bias_noise", "accel_bias_noise", "gps_pos_noise", "gps_vel_noise",
                "gps_vel_vert_scale", "gps_pos_correlation_inflation", "gps_vel_correlation_inflation", "baro_noise",
                "mag_noise", "range_noise", "flow_noise", "init_tilt_sigma", "init_gyro_bias_sigma",
                "init_accel_bias_sigma", "init_vel_sigma")


class _Noises:
    """Each of NOISE_FIELDS as an (N,) array: one value per vehicle."""

    def __init__(self, params: list[EkfParams]) -> None:
        for f in NOISE_FIELDS:
            setattr(self, f, np.array([getattr(p, f) for p in params], float))


@numba.njit(cache=True)
def _flow_usable(quality, distance, range_valid, max_height, also, out):
    """Ekf.flow_usable per vehicle (quality > 0, the range valid, 0.3 m < distance < max_height), and with
    ``also`` (N,) bool."""
    for v in range(out.shape[0]):
        out[v] = quality[v] > 0 and range_valid[v] and distance[v] < max_height and distance[v] > 0.3 and also[v]
    return out


@numba.njit(cache=True)
def _mark_aided(t, used, initialised, accepted, col, last_aiding_t):
    for v in range(used.shape[0]):
        if used[v] and initialised[v] and accepted[v, col]:
            last_aiding_t[v] = t


@numba.njit(cache=True)
def _euler_all(rot, out):
    for v in range(rot.shape[0]):
        r, p, y = rotation_to_euler(rot[v])
        out[v, 0] = r
        out[v, 1] = p
        out[v, 2] = y


@numba.njit(cache=True)
def _align(accel, mag, declination, rot_out):
    """Initial attitude from a resting accelerometer (tilt) and the magnetometer (heading)."""
    for v in range(accel.shape[0]):
        fx, fy, fz = accel[v, 0], accel[v, 1], accel[v, 2]
        roll = math.atan2(fy, fz)
        pitch = math.atan2(-fx, math.sqrt(fy * fy + fz * fz))
        cr, sr = math.cos(roll), math.sin(roll)
        cp, sp = math.cos(pitch), math.sin(pitch)
        y1 = cr * mag[v, 1] - sr * mag[v, 2]
        z1 = sr * mag[v, 1] + cr * mag[v, 2]
        lx = cp * mag[v, 0] + sp * z1
        yaw = wrap_pi(0.5 * math.pi - declination - math.atan2(y1, lx))
        euler_to_rotation(roll, pitch, yaw, rot_out[v])


# the height and vertical-velocity sources and their kinds (EKF2 ReferenceType: pressure, GNSS, ground)
_VERTICAL_COLS = np.array([C_BARO, C_GNSS_POS + 2, C_GNSS_VEL + 2, C_RANGE], dtype=np.int64)
_VERTICAL_KINDS = np.array([0, 1, 1, 2], dtype=np.int64)


@numba.njit(cache=True)
def _vertical_accel_check(t, innov, innov_var, innov_t, clipping, initialised, clip_counter, time_bad, time_good,
                          last_hgt_fused, bad_acc, reset_out, fresh_out, limit, test_lim, test_min, probation,
                          reset_delay, hgt_timeout):
    """Ekf.check_vertical_accel for every vehicle, in place. Returns flags: 1 if any vehicle's height must be
    reset (reset_out), 2 if any newly declared bad_acc_vertical (fresh_out), 4 if any is bad or clipping
    (the next prediction inflates its accelerometer noise)."""
    flags = 0
    for v in range(innov.shape[0]):
        lim = np.zeros(3, dtype=np.bool_)
        mn = np.zeros(3, dtype=np.bool_)
        for j in range(_VERTICAL_COLS.size):
            c = _VERTICAL_COLS[j]
            var = innov_var[v, c]
            if t - innov_t[v, c] <= 1.0 and var > 1e-12:
                ratio = innov[v, c] / math.sqrt(var)
                kind = _VERTICAL_KINDS[j]
                if ratio > test_lim:
                    lim[kind] = True
                if ratio > test_min:
                    mn[kind] = True
        medium = lim[0] or lim[1] or lim[2]
        high = False
        for a in range(3):
            for b in range(3):
                if a != b and lim[a] and mn[b]:
                    high = True
        if clipping[v] and clip_counter[v] < limit:
            clip_counter[v] += 1
        elif clip_counter[v] > 0:
            clip_counter[v] -= 1
        bad = (((clip_counter[v] > 0) and medium) or high) and initialised[v]
        if bad:
            time_bad[v] = t
        else:
            time_good[v] = t
        fresh_out[v] = False
        if bad_acc[v]:
            bad_acc[v] = t - time_bad[v] < probation
        else:
            bad_acc[v] = bad
            if bad:
                fresh_out[v] = True
                flags |= 2
        if bad_acc[v] or clipping[v]:
            flags |= 4
        r = initialised[v] and (t - time_good[v] > reset_delay or t - last_hgt_fused[v] > hgt_timeout)
        reset_out[v] = r
        if r:
            flags |= 1
    return flags


class Ekf:
    """EKF of N vehicles. Arrays are public so runtimes and tests can read them without copies."""

    def __init__(self, params: EkfParams | list[EkfParams], n: int, declination_rad: float) -> None:
        per_vehicle = list(params) if isinstance(params, (list, tuple)) else [params] * n
        if len(per_vehicle) != n:
            raise ValueError(f"{len(per_vehicle)} EKF parameter sets for {n} vehicles")
        base = per_vehicle[0]
        for q in per_vehicle[1:]:
            if any(getattr(q, f) != getattr(base, f) for f in base.__dataclass_fields__ if f not in NOISE_FIELDS):
                raise ValueError("the vehicles of one filter may differ in their noises only, not gates or periods")
        self.params = base  # gates, periods, timeouts
        self.q = _Noises(per_vehicle)  # the noises, per vehicle
        self.n = n
        self.declination = declination_rad
        self.pos = np.zeros((n, 3))
        self.vel = np.zeros((n, 3))
        self.rot = np.tile(np.eye(3), (n, 1, 1))
        self.gyro_bias = np.zeros((n, 3))
        self.accel_bias = np.zeros((n, 3))
        self.cov = np.tile(np.eye(k.NX), (n, 1, 1))
        self.initialised = np.zeros(n, dtype=bool)
        self.baro_offset = np.zeros(n)
        self.innov = np.zeros((n, N_INNOV))
        self.innov_var = np.zeros((n, N_INNOV))
        self.test_ratio = np.zeros((n, N_INNOV))
        self.accepted = np.zeros((n, N_INNOV), dtype=bool)
        self.last_gnss_pos_fused_t = np.zeros(n)
        self.last_gnss_vel_fused_t = np.zeros(n)
        self.last_aiding_t = np.zeros(n)  # the last fusion that bounds horizontal drift (GNSS pos/vel, flow)
        self.gnss_pos_resets = np.zeros(n, dtype=np.int64)
        self.gnss_vel_resets = np.zeros(n, dtype=np.int64)
        # vertical-acceleration health (check_vertical_accel)
        self.innov_t = np.full((n, N_INNOV), -np.inf)  # when each column last had a measurement
        self.last_hgt_fused_t = np.zeros(n)
        self.bad_acc_vertical = np.zeros(n, dtype=bool)
        self.time_bad_vert_accel = np.full(n, -np.inf)
        self.time_good_vert_accel = np.zeros(n)
        self.clip_counter = np.zeros(n, dtype=np.int64)
        self.accel_clipping = np.zeros(n, dtype=bool)  # the last IMU sample clipped
        self.height_resets = np.zeros(n, dtype=np.int64)
        self.height_reset_to = np.full(n, "", dtype=object)  # "GNSS" or "barometer": the last reset's source
        self._no_clipping = np.zeros(n, dtype=bool)
        self._all = np.ones(n, dtype=bool)  # every vehicle (read only)
        self._all.flags.writeable = False
        self._no_reset = np.zeros(n, dtype=bool)
        self._clip_dt, self._clip_limit = None, 1
        self._reset_mask = np.zeros(n, dtype=bool)
        self.newly_bad = np.zeros(n, dtype=bool)  # declared bad_acc_vertical in the last check
        self.any_newly_bad = False
        self.any_height_reset = False  # some vehicle's height was reset in the last check
        self._inflate = False  # some vehicle's next prediction takes BADACC_BIAS_PNOISE
        self.rates = np.zeros((n, 3))
        self._euler = np.zeros((n, 3))
        self._euler_stale = True

    # -- initialisation ----------------------------------------------------------------------
    def initialise(self, mask: np.ndarray, pos_enu: np.ndarray, accel: np.ndarray, mag: np.ndarray,
                   baro_alt: np.ndarray, eph: np.ndarray, epv: np.ndarray, t: float,
                   on_ground: np.ndarray | None = None, ground_sigma: float = 0.05,
                   ground_z: np.ndarray | None = None) -> None:
        """Align vehicles in ``mask`` at rest: tilt from gravity, heading from the magnetometer.

        A vehicle that starts on the ground takes the ground (z = 0, or ground_z (N,): the terrain's height
        where it is parked, its home's altitude) as its height reference and zeroes its barometer there,
        as PX4 references height to where the EKF initialised.
        """
        idx = np.flatnonzero(mask & ~self.initialised)
        if idx.size == 0:
            return
        q = self.q
        rot = np.empty((idx.size, 3, 3))
        _align(np.ascontiguousarray(accel[idx]), np.ascontiguousarray(mag[idx]), self.declination, rot)
        self.rot[idx] = rot
        self.pos[idx] = pos_enu[idx]
        sig_z = np.maximum(epv[idx], q.gps_pos_noise[idx])
        if on_ground is not None:
            grounded = on_ground[idx]
            self.pos[idx[grounded], 2] = 0.0 if ground_z is None else ground_z[idx[grounded]]
            sig_z = np.where(grounded, ground_sigma, sig_z)
        self.vel[idx] = 0.0
        self.baro_offset[idx] = baro_alt[idx] - self.pos[idx, 2]
        self._initial_covariance(idx, np.stack([np.maximum(eph[idx], q.gps_pos_noise[idx])] * 2 + [sig_z], 1))
        # The alignment maps the accelerometer's bias and noise and the magnetometer's noise into
        # attitude errors (levelling on a biased accelerometer tilts the estimate, and the mag's
        # heading inherits that tilt through the field's inclination). Linearise the alignment and
        # carry those covariances and the tilt/bias correlation into P.
        j_f, j_m = self._alignment_jacobians(np.ascontiguousarray(accel[idx]), np.ascontiguousarray(mag[idx]), rot)
        col = lambda a: a[idx, None, None]  # noqa: E731 - a vehicle's value against its matrices
        sb2 = col(q.init_accel_bias_sigma) ** 2
        jt = lambda j: np.transpose(j, (0, 2, 1))  # noqa: E731
        self.cov[idx, 6:9, 6:9] = (np.eye(3) * col(q.init_tilt_sigma) ** 2 + (sb2 + col(q.accel_noise) ** 2) * j_f @ jt(j_f)
                                   + col(q.mag_noise) ** 2 * j_m @ jt(j_m))
        self.cov[idx, 6:9, 12:15] = -sb2 * j_f
        self.cov[idx, 12:15, 6:9] = -sb2 * jt(j_f)
        self.last_gnss_pos_fused_t[idx] = t
        self.last_gnss_vel_fused_t[idx] = t
        self.last_aiding_t[idx] = t
        self.last_hgt_fused_t[idx] = t
        self.time_good_vert_accel[idx] = t
        self.initialised[idx] = True
        self._euler_stale = True

    def _initial_covariance(self, idx: np.ndarray, pos_sigma: np.ndarray) -> None:
        """A diagonal P for the vehicles idx: position sigmas (M, 3) as given, velocity, tilt and the biases
        at their initial sigmas (EKF2_* init parameters)."""
        q = self.q
        sig = np.concatenate([
            pos_sigma,
            np.repeat(q.init_vel_sigma[idx, None], 3, axis=1),
            np.repeat(q.init_tilt_sigma[idx, None], 3, axis=1),
            np.repeat(q.init_gyro_bias_sigma[idx, None], 3, axis=1),
            np.repeat(q.init_accel_bias_sigma[idx, None], 3, axis=1),
        ], axis=1)
        self.cov[idx] = np.einsum("ni,ij->nij", sig ** 2, np.eye(k.NX))

    def restart(self, rows, pos_enu: np.ndarray, vel_enu: np.ndarray, rot: np.ndarray, t: float) -> None:
        """Start the filter of the vehicles in ``rows`` again on the given state (the truth, when the
        simulator puts a vehicle back in the air: zuav.runtime.stack.VehicleStack.respawn), its biases
        at zero and its covariance at its initial values, as if it had just aligned there."""
        idx = np.asarray(rows, dtype=np.int64).reshape(-1)
        if idx.size == 0:
            return
        q = self.q
        self.pos[idx], self.vel[idx], self.rot[idx] = pos_enu, vel_enu, rot
        self.gyro_bias[idx] = 0.0
        self.accel_bias[idx] = 0.0
        self._initial_covariance(idx, np.repeat(q.gps_pos_noise[idx, None], 3, axis=1))
        for a in (self.innov, self.innov_var, self.test_ratio):
            a[idx] = 0.0
        self.accepted[idx] = False
        self.last_gnss_pos_fused_t[idx] = self.last_gnss_vel_fused_t[idx] = self.last_aiding_t[idx] = t
        self.last_hgt_fused_t[idx] = self.time_good_vert_accel[idx] = t
        self.innov_t[idx] = -np.inf
        self.bad_acc_vertical[idx] = False
        self.clip_counter[idx] = 0
        self.initialised[idx] = True
        self._euler_stale = True

    def _alignment_jacobians(self, accel: np.ndarray, mag: np.ndarray, rot: np.ndarray):
        """d(attitude)/d(accel) and d(attitude)/d(mag) of the alignment, (m, 3, 3) each, by differences."""
        out = []
        for meas, eps in ((accel, 1e-4), (mag, 1e-9)):
            jac = np.empty((meas.shape[0], 3, 3))
            for i in range(3):
                pert = meas.copy()
                pert[:, i] += eps
                r2 = np.empty_like(rot)
                if meas is accel:
                    _align(pert, mag, self.declination, r2)
                else:
                    _align(accel, pert, self.declination, r2)
                d = r2 @ np.transpose(rot, (0, 2, 1))
                jac[:, :, i] = 0.5 * np.stack([d[:, 2, 1] - d[:, 1, 2], d[:, 0, 2] - d[:, 2, 0],
                                               d[:, 1, 0] - d[:, 0, 1]], axis=1) / eps
            out.append(jac)
        return out

    # -- prediction ---------------------------------------------------------------------------
    def predict(self, gyro: np.ndarray, accel: np.ndarray, dt: float) -> None:
        p = self.params
        q = self.q
        k.predict(self.pos, self.vel, self.rot, self.gyro_bias, self.accel_bias, self.cov, gyro, accel, dt,
                  p.filter_period_s, p.gravity, q.gyro_noise, self.accel_noise(), q.gyro_bias_noise, q.accel_bias_noise,
                  self.initialised, self.rates)
        self._euler_stale = True

    def accel_noise(self) -> np.ndarray:
        """The prediction's accelerometer noise per vehicle: EKF2_ACC_NOISE, or BADACC_BIAS_PNOISE while
        bad_acc_vertical or the axis clipped (EKF2 covariance.cpp)."""
        if self._inflate:
            return np.where(self.bad_acc_vertical | self.accel_clipping, self.params.bad_acc_accel_noise,
                            self.q.accel_noise)
        return self.q.accel_noise

    # -- fusions ------------------------------------------------------------------------------
    def fuse_gnss(self, pos_enu: np.ndarray, vel_enu: np.ndarray, eph: np.ndarray, epv: np.ndarray,
                  sacc: np.ndarray, has_fix: np.ndarray, t: float) -> None:
        """GNSS position and velocity (ENU), with the 7-s reset to GNSS after continuous rejection (the
        fusion and its bookkeeping in one kernel, zuav.models.ekf_kernels.fuse_gnss)."""
        p, q = self.params, self.q
        n = self.n
        var_pos, var_vel = np.empty((n, 3)), np.empty((n, 3))
        reset_pos, reset_vel = np.empty(n, dtype=np.bool_), np.empty(n, dtype=np.bool_)
        due = k.fuse_gnss(self.pos, self.vel, self.rot, self.gyro_bias, self.accel_bias, self.cov, pos_enu, vel_enu,
                          eph, epv, sacc, has_fix, self.initialised, q.gps_pos_correlation_inflation,
                          q.gps_vel_correlation_inflation, q.gps_pos_noise, q.gps_vel_noise, q.gps_vel_vert_scale,
                          float(p.gps_pos_gate), float(p.gps_vel_gate), self.innov, self.innov_var, self.test_ratio,
                          self.accepted, C_GNSS_POS, C_GNSS_VEL, t, float(p.reset_timeout_s), self.innov_t,
                          self.last_hgt_fused_t, self.last_gnss_pos_fused_t, self.last_gnss_vel_fused_t,
                          self.last_aiding_t, var_pos, var_vel, reset_pos, reset_vel)
        self._euler_stale = True
        if due & 1:
            self._reset_block(reset_pos, 0, pos_enu, var_pos, self.pos)
            self.gnss_pos_resets[reset_pos] += 1
            self.last_gnss_pos_fused_t[reset_pos] = t
        if due & 2:
            self._reset_block(reset_vel, 3, vel_enu, var_vel, self.vel)
            self.gnss_vel_resets[reset_vel] += 1
            self.last_gnss_vel_fused_t[reset_vel] = t

    def _reset_block(self, mask, i0, value, var, target) -> None:
        idx = np.flatnonzero(mask)
        target[idx] = value[idx]
        self.cov[idx, i0:i0 + 3, :] = 0.0
        self.cov[idx, :, i0:i0 + 3] = 0.0
        for j in range(3):
            self.cov[idx, i0 + j, i0 + j] = var[idx, j]

    def fuse_baro(self, baro_alt: np.ndarray, has_data: np.ndarray, t: float = 0.0) -> None:
        p = self.params
        k.fuse_height(self.pos, self.vel, self.rot, self.gyro_bias, self.accel_bias, self.cov,
                      baro_alt - self.baro_offset, self.q.baro_noise, p.baro_gate, has_data & self.initialised,
                      self.innov, self.innov_var, self.test_ratio, self.accepted, C_BARO, t, self.innov_t,
                      self.last_hgt_fused_t)
        self._euler_stale = True

    def fuse_mag(self, mag_body: np.ndarray, field_enu: np.ndarray, has_data: np.ndarray) -> None:
        """Three-axis magnetometer against the known Earth field: h = R^T m, dh/dtheta = R^T [m]x.

        Fusing the vector (not a heading computed with the estimated tilt) keeps tilt errors from
        leaking into heading unmodelled, which at an inclination of ~64 deg doubles them.
        """
        k.fuse_mag(self.pos, self.vel, self.rot, self.gyro_bias, self.accel_bias, self.cov, mag_body,
                   np.asarray(field_enu, float), self.q.mag_noise, self.params.mag_gate, has_data & self.initialised,
                   self.innov, self.innov_var, self.test_ratio, self.accepted, C_MAG)
        self._euler_stale = True

    def fuse_range(self, distance: np.ndarray, valid: np.ndarray, ground: np.ndarray | None = None,
                   t: float = 0.0) -> None:
        """The rangefinder as a height above the ground below EKF2_RNG_A_HMAX. ground (N,): the terrain's
        height under the estimate, from the vehicle's map (None: the plane z = 0). PX4 estimates the
        terrain from the rangefinder itself instead; a map is ArduPilot's way (its terrain database,
        TERRAIN_ENABLE); the map's slope times the horizontal error is not in the Jacobian."""
        p = self.params
        height = distance * self.rot[:, 2, 2]
        use = valid & (height < p.range_max_height)
        k.fuse_height(self.pos, self.vel, self.rot, self.gyro_bias, self.accel_bias, self.cov,
                      height if ground is None else height + ground, self.q.range_noise, p.range_gate,
                      use & self.initialised, self.innov, self.innov_var, self.test_ratio, self.accepted, C_RANGE, t,
                      self.innov_t, self.last_hgt_fused_t)
        self._euler_stale = True

    # -- vertical-acceleration health (the kernel: _vertical_accel_check) --------------------------
    def check_vertical_accel(self, t: float, dt: float, clipping: np.ndarray | None = None) -> np.ndarray:
        """EKF2's checkVerticalAccelerationHealth and its height reset, after the step's fusions.

        clipping (N,): the step's IMU sample clipped (None: it did not). A source takes part while it had a
        measurement within the last second. Returns the vehicles whose height was reset in this step."""
        p = self.params
        flags = _vertical_accel_check(t, *self.vertical_accel_arguments(dt, clipping), p.vert_innov_test_lim,
                                      p.vert_innov_test_min, p.bad_acc_probation_s, p.bad_acc_reset_delay_s,
                                      p.hgt_fusion_timeout_s)
        return self.vertical_accel_checked(t, flags)

    def vertical_accel_arguments(self, dt: float, clipping: np.ndarray | None = None) -> tuple:
        """The check's state arguments after t (its parameters follow them; zuav.runtime.stack_kernels calls the
        kernel inside the IMU step's)."""
        if clipping is None:
            self.accel_clipping = self._no_clipping
        else:
            self.accel_clipping = np.asarray(clipping, bool)
        return (self.innov, self.innov_var, self.innov_t, self.accel_clipping, self.initialised, self.clip_counter,
                self.time_bad_vert_accel, self.time_good_vert_accel, self.last_hgt_fused_t, self.bad_acc_vertical,
                self._reset_mask, self.newly_bad, self.clip_limit(dt))

    def clip_limit(self, dt: float) -> int:
        """More than half of the last second's samples clipping: bad_acc_clipping (steps of dt)."""
        if dt != self._clip_dt:
            self._clip_dt, self._clip_limit = dt, max(1, int(round(1.0 / dt)))
        return self._clip_limit

    def vertical_accel_checked(self, t: float, flags: int) -> np.ndarray:
        """What the kernel's flags mean: the marks, and the height resets it asks for (the vehicles reset)."""
        self.any_newly_bad = bool(flags & 2)
        self._inflate = bool(flags & 4)
        self.any_height_reset = bool(flags & 1)
        if not self.any_height_reset:
            return self._no_reset
        reset = self._reset_mask.copy()
        self._reset_height(reset, t)
        return reset

    def _reset_height(self, mask: np.ndarray, t: float) -> None:
        """Height (and vertical velocity) to the height source: GNSS while it is heard (PX4's
        EKF2_HGT_REF = GNSS), else the barometer; the vertical velocity to GNSS's, else zero. The value is
        the last measurement (state plus its innovation); its variance that innovation's."""
        idx = np.flatnonzero(mask)
        gps = t - self.innov_t[idx, C_GNSS_POS + 2] <= 1.0
        col = np.where(gps, C_GNSS_POS + 2, C_BARO)
        heard = t - self.innov_t[idx, col] <= 1.0
        idx, col, gps = idx[heard], col[heard], gps[heard]
        if idx.size == 0:
            return
        z = self.pos[idx, 2] + self.innov[idx, col]
        var_z = np.maximum(self.innov_var[idx, col], 1e-4)
        vz = np.where(gps, self.vel[idx, 2] + self.innov[idx, C_GNSS_VEL + 2], 0.0)
        var_vz = np.where(gps, np.maximum(self.innov_var[idx, C_GNSS_VEL + 2], 1e-4), self.q.init_vel_sigma[idx] ** 2)
        for i, value, var in ((2, z, var_z), (5, vz, var_vz)):
            self.cov[idx, i, :] = 0.0
            self.cov[idx, :, i] = 0.0
            self.cov[idx, i, i] = var
            (self.pos if i == 2 else self.vel)[idx, 2] = value
        for c in (C_BARO, C_GNSS_POS + 2, C_GNSS_VEL + 2, C_RANGE):  # resetAidSourceStatusZeroInnovation
            self.innov[idx, c] = 0.0
        self.time_good_vert_accel[idx] = t
        self.last_hgt_fused_t[idx] = t
        self.height_resets[idx] += 1
        self.height_reset_to[idx] = np.where(gps, "GNSS", "barometer")

    def flow_usable(self, quality: np.ndarray, distance: np.ndarray, range_valid: np.ndarray,
                    also: np.ndarray | None = None) -> np.ndarray:
        """(N,) the vehicles whose flow sample the filter can use (and, given ``also``, those of it)."""
        return _flow_usable(quality, distance, range_valid, float(self.params.range_max_height),
                            self._all if also is None else also, np.empty(self.n, dtype=np.bool_))

    def fuse_flow(self, flow: np.ndarray, quality: np.ndarray, distance: np.ndarray, range_valid: np.ndarray):
        """Translational flow = (R^T v)_xy / distance; fused with the rangefinder's distance."""
        p = self.params
        use = self.flow_usable(quality, distance, range_valid, self.initialised)
        k.fuse_flow(self.pos, self.vel, self.rot, self.gyro_bias, self.accel_bias, self.cov, flow, distance,
                    self.q.flow_noise, p.flow_gate, use, self.innov, self.innov_var, self.test_ratio, self.accepted,
                    C_FLOW)
        self._euler_stale = True

    def flow_aided(self, t: float, used: np.ndarray) -> None:
        """After fuse_flow at t: the vehicles whose flow was used and accepted were aided."""
        _mark_aided(t, used, self.initialised, self.accepted, C_FLOW, self.last_aiding_t)

    def aiding_timed_out(self, t: float) -> np.ndarray:
        """(N,) no aiding fusion for longer than EKF2_NOAID_TOUT: the horizontal solution is invalid."""
        return self.initialised & (t - self.last_aiding_t > self.params.noaid_timeout_s)

    # -- outputs ------------------------------------------------------------------------------
    @property
    def euler(self) -> np.ndarray:
        """(N, 3) estimated roll, pitch, yaw."""
        if self._euler_stale:
            _euler_all(self.rot, self._euler)
            self._euler_stale = False
        return self._euler

    @property
    def pos_sigma_h(self) -> np.ndarray:
        """1-sigma horizontal position uncertainty (the larger axis) [m], PX4's eph."""
        return np.sqrt(np.maximum(self.cov[:, 0, 0], self.cov[:, 1, 1]))

    @property
    def pos_sigma_v(self) -> np.ndarray:
        return np.sqrt(self.cov[:, 2, 2])

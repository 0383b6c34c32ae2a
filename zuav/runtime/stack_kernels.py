"""The common physics steps of VehicleStack as one compiled call each (issue #20: the one-vehicle step).

Four steps in five sample only the IMU (the other sensors run at 50 Hz or less), and nine in ten are not
autopilot ticks. On such steps VehicleStack.step spent most of its time between kernels: a dozen numba
calls, each unboxing its arrays, and the Python around them (the readings dictionary, properties, masks).
These kernels call the same kernels, in the same order, on the same arrays, so a step taken through them
is the same to the bit as one taken through the models' methods (tests/test_fast_paths.py compares whole
runs); what is rare or needs Python (a fault, an acoustic tone, a height reset, a crash, a tick) takes the
methods' path.

Their arrays reach them in one argument, a ``StepArrays`` (a numba StructRef built once per stack by
``step_arrays``): unboxing some sixty arguments on each call cost more than the arithmetic of one vehicle
(~5 us of ~7.5 per call, measured). It holds references to the stack's own arrays, which every model
updates in place and never rebinds; tests/test_fast_paths.py checks that after flights that exercise them.
Values that can change during a run (the time, the autopilot's parameters, the IMU's noise draw) are
arguments.

- ``imu_step``: the IMU's sample (zuav.models.sensors.imu._sample), the filter's copy of it, the EKF's
  prediction (zuav.models.ekf_kernels.predict) and EKF2's vertical-acceleration check
  (zuav.models.estimator._vertical_accel_check): the estimate of a step where only the IMU is due.
- ``sensor_step``: the estimate of a step where the IMU and the 50-Hz sensors are due, with or without a
  GNSS fix: the IMU's sample and the prediction as imu_step, the barometer, magnetometer, range and flow
  fusions with the three residual detectors between them, and the vertical-acceleration check; it stops
  for Python after the prediction when a fix is due (its fusion, clock and detectors stay Python's) and
  where a detector found something (VehicleStack._estimate_sensors goes on after it).
- ``dynamics_step``: the RK4 step of VehicleStack.advance.
- ``control_step``: the wind observer, the trajectory's time stretch and setpoint sample, the estimated
  Euler angles, the LQR tracking controller and the mixer (zuav.models.controller, .autopilot, .dynamics),
  the crashed vehicles' motors held off, the flight metrics (zuav.runtime.metrics._update) and the
  referee's ground and obstacle check (zuav.models.referee._ground_and_obstacles): everything between the
  estimate and the observers on a step that is not an autopilot tick.
"""

from __future__ import annotations

import numba
from numba.core import types
from numba.experimental import structref

import numpy as np

from zuav.models.autopilot import sample_setpoints, stretch_time
from zuav.models.controller import observe_wind, track
from zuav.models.detectors import _flow_check, _range_check, _residual_check
from zuav.models.dynamics import _step_dynamics, mix
from zuav.models.ekf_kernels import fuse_flow, fuse_height, fuse_mag, predict
from zuav.models.estimator import (C_BARO, C_FLOW, C_MAG, C_RANGE, _euler_all, _flow_usable, _mark_aided,
                                   _vertical_accel_check)
from zuav.models.referee import _ground_and_obstacles
from zuav.models.sensors.imu import _sample
from zuav.runtime.metrics import _update

# the wind observer holds its estimate below this height above the ground: the feet on it
# (VehicleStack.control passes the same 0.1 m)
WIND_MIN_HEIGHT_M = 0.1


@structref.register
class StepArraysType(types.StructRef):
    def preprocess_fields(self, fields):
        return tuple((name, types.unliteral(typ)) for name, typ in fields)


class StepArrays(structref.StructRefProxy):
    """The arrays (and fixed numbers) of one VehicleStack the step kernels use; see step_arrays."""


# (what, where in the stack)
FIELDS = (
    # the truth the IMU samples
    ("mean_rates", "mean_rates"), ("force", "specific_force"), ("state", "state"), ("motors", "motors"),
    ("landed", "landed"), ("truth_rot", "rot"), ("ground_grid", "terrain.grid"), ("ground_hdr", "terrain.hdr"),
    # the IMU
    ("imu_bg", "imu.gyro_bias"), ("imu_ba", "imu.accel_bias"), ("gyro", "imu.gyro"), ("accel", "imu.accel"),
    ("g_turn_on", "imu.gyro_turn_on"), ("a_turn_on", "imu.accel_turn_on"),
    ("held_gyro", "_imu_gyro"), ("held_accel", "_imu_accel"),
    # the filter
    ("pos", "ekf.pos"), ("vel", "ekf.vel"), ("rot", "ekf.rot"), ("bg", "ekf.gyro_bias"), ("ba", "ekf.accel_bias"),
    ("cov", "ekf.cov"), ("q_gyro", "ekf.q.gyro_noise"), ("q_accel", "ekf.q.accel_noise"),
    ("q_gyro_bias", "ekf.q.gyro_bias_noise"), ("q_accel_bias", "ekf.q.accel_bias_noise"),
    ("initialised", "ekf.initialised"), ("est_rates", "ekf.rates"), ("euler", "ekf._euler"),
    ("innov", "ekf.innov"), ("innov_var", "ekf.innov_var"), ("innov_t", "ekf.innov_t"),
    ("no_clipping", "ekf._no_clipping"), ("clip_counter", "ekf.clip_counter"),
    ("time_bad", "ekf.time_bad_vert_accel"), ("time_good", "ekf.time_good_vert_accel"),
    ("last_hgt_fused", "ekf.last_hgt_fused_t"), ("bad_acc", "ekf.bad_acc_vertical"), ("reset_out", "ekf._reset_mask"),
    ("fresh_out", "ekf.newly_bad"),
    # the autopilot's trajectory and modes
    ("t_start", "autopilot.t_start"), ("duration", "autopilot.duration"), ("p0", "autopilot.p0"),
    ("v0", "autopilot.v0"), ("a0", "autopilot.a0"), ("alpha", "autopilot.alpha"), ("beta", "autopilot.beta"),
    ("gamma", "autopilot.gamma"), ("post_vel", "autopilot.post_vel"), ("p_ref", "autopilot.p_ref"),
    ("v_ref", "autopilot.v_ref"), ("a_ref", "autopilot.a_ref"), ("yaw_ref", "autopilot.yaw_ref"),
    ("armed", "autopilot.armed"), ("mode", "autopilot.mode"), ("touchdown", "autopilot.touchdown"),
    # the controller and the motors
    ("gain", "gain"), ("limits", "limits"), ("integral", "integral"), ("saturated", "saturated"),
    ("wrench", "wrench"), ("params", "_p"), ("thrust_cmd", "thrust_cmd"), ("wind_estimate", "wind_estimate"),
    # the metrics
    ("max_track", "metrics.max_tracking_error_m"), ("max_est", "metrics.max_estimation_error_m"),
    ("path", "metrics.path_length_m"), ("last", "metrics._last"), ("limited_s", "metrics.tilt_limited_s"),
    # the referee and its scene
    ("crashed", "referee.crashed"), ("kinds", "referee.obstacles.kinds"), ("geo", "referee.obstacles.geo"),
    ("poly", "referee.obstacles.poly"), ("nverts", "referee.obstacles.nverts"),
    ("hit_kind", "referee._hit_kind"), ("hit_obstacle", "referee._hit_obstacle"),
    ("tgrid", "referee.obstacles.terrain.grid"), ("thdr", "referee.obstacles.terrain.hdr"),
    # the 50-Hz sensors' fusions (sensor_step): the filter's
    ("baro_offset", "ekf.baro_offset"), ("q_baro", "ekf.q.baro_noise"), ("q_mag", "ekf.q.mag_noise"),
    ("q_range", "ekf.q.range_noise"), ("q_flow", "ekf.q.flow_noise"), ("field_enu", "field_enu"),
    ("test_ratio", "ekf.test_ratio"), ("accepted", "ekf.accepted"), ("last_aiding", "ekf.last_aiding_t"),
    # and the detectors' (their residuals, alarm flags, statistics)
    ("baro_residual", "detectors.baro_residual"), ("range_residual", "detectors.range_residual"),
    ("flow_residual", "detectors.flow_residual"), ("det_flags", "detectors._flags"),
    ("attack_start", "detectors.attack_start"), ("det_gnss_t", "detectors._gnss_t"),
    ("det_gnss_vel", "detectors._gnss_vel"), ("det_zero", "detectors._zero"), ("st_value", "detectors.stats._value"),
    ("st_max", "detectors.stats._max"), ("st_max_before", "detectors.stats._max_before"),
    ("st_top", "detectors.stats._top"), ("st_grew", "detectors.stats._grew"), ("det_off", "_det_off"),
)
# numbers fixed for the stack's life (its step length and models' parameters), after the arrays
CONSTANTS = ("dt", "g_sigma", "a_sigma", "g_walk", "a_walk", "g_phi", "a_phi", "g_range", "a_range", "period",
             "gravity", "quad_gravity", "clip_limit", "test_lim", "test_min", "probation", "reset_delay",
             "hgt_timeout", "mass", "drag_linear", "wind_alpha", "radius", "cos_tilt",
             # sensor_step: the filter's gates and EKF2_RNG_A_HMAX, the detectors' gains (Detectors.update_*'s
             # min(dt / tau, 1)), bounds and GNSS freshness, the rows of their statistics
             "baro_gate", "mag_gate", "range_gate", "flow_gate", "range_max_h", "k_baro", "baro_bound", "k_range",
             "range_bound", "k_flow", "flow_bound", "gnss_fresh", "j_baro", "j_range", "j_flow")

structref.define_proxy(StepArrays, StepArraysType, [name for name, _ in FIELDS] + list(CONSTANTS))


def _find(stack, where: str):
    obj = stack
    for part in where.split("."):
        obj = getattr(obj, part)
    return obj


def step_arrays(stack) -> StepArrays:
    """The StepArrays of a VehicleStack (its dt fixed; the IMU's coefficients for it computed here)."""
    p, e = stack.params, stack.ekf.params
    dt = stack.dt
    coeffs = stack.imu.coefficients(dt)
    limit = stack.ekf.clip_limit(dt)
    ref = stack.referee
    det, div = stack.detectors, stack.dividers
    dp, row = det.params, det.stats._row
    constants = (dt, *coeffs, e.filter_period_s, e.gravity, p.gravity, limit, e.vert_innov_test_lim,
                 e.vert_innov_test_min, e.bad_acc_probation_s, e.bad_acc_reset_delay_s, e.hgt_fusion_timeout_s,
                 p.mass, p.drag_linear, dt / stack._wind_tau, ref.radius, ref._cos_tilt,
                 e.baro_gate, e.mag_gate, e.range_gate, e.flow_gate, float(e.range_max_height),
                 min(div["baro"] * dt / dp.baro_gnss_tau_s, 1.0), dp.baro_gnss_bound_m,
                 min(div["range"] * dt / dp.range_gnss_tau_s, 1.0), dp.range_gnss_bound_m,
                 min(div["flow"] * dt / dp.gnss_flow_tau_s, 1.0), dp.gnss_flow_bound_m_s, dp.gnss_fresh_s,
                 row["baro_gnss"], row["range_gnss"], row["gnss_flow"])
    return _new_step_arrays(*(_find(stack, where) for _, where in FIELDS), *(float(c) if not isinstance(c, int)
                                                                             else c for c in constants))


def shared_arrays(stack, s: StepArrays) -> list[str]:
    """The fields of s that no longer hold the stack's arrays (for tests: should be none). Compiled on its
    first call, not cached: it reads every field's data address."""
    global _addresses
    if _addresses is None:
        arrays = [name for name, _ in FIELDS]
        ns: dict = {}
        code = "def addresses(s):\n    return (" + "".join(f"s.{a}.ctypes.data, " for a in arrays) + ")\n"
        exec(code, ns)  # noqa: S102 - one read per field
        _addresses = numba.njit(ns["addresses"])
    held = _addresses(s)
    return [where for (_, where), address in zip(FIELDS, held)
            if _find(stack, where).__array_interface__["data"][0] != address]


_addresses = None


# the proxy's constructor, compiled and cached (the proxy's own is compiled anew in every process): the
# values of FIELDS and CONSTANTS, in that order
@numba.njit(cache=True)
def _new_step_arrays(*values):
    return StepArrays(*values)


@numba.njit(cache=True)
def imu_step(s, t, noise, k, q_accel):
    """Imu.sample (its noise: noise[:, k, :], NoiseBank.draw_at), the held sample, Ekf.predict (q_accel: its
    accelerometer noise, inflated or not) and Ekf.check_vertical_accel's kernel; returns its flags."""
    _sample(s.mean_rates, s.force, noise[:, k, :], s.imu_bg, s.imu_ba, s.g_sigma, s.a_sigma, s.g_walk, s.a_walk, s.g_phi,
            s.a_phi, s.g_range, s.a_range, s.gyro, s.accel, s.g_turn_on, s.a_turn_on)
    s.held_gyro[:] = s.gyro
    s.held_accel[:] = s.accel
    predict(s.pos, s.vel, s.rot, s.bg, s.ba, s.cov, s.held_gyro, s.held_accel, s.dt, s.period, s.gravity, s.q_gyro,
            q_accel, s.q_gyro_bias, s.q_accel_bias, s.initialised, s.est_rates)
    return _vertical_accel_check(t, s.innov, s.innov_var, s.innov_t, s.no_clipping, s.initialised, s.clip_counter,
                                 s.time_bad, s.time_good, s.last_hgt_fused, s.bad_acc, s.reset_out, s.fresh_out,
                                 s.clip_limit, s.test_lim, s.test_min, s.probation, s.reset_delay, s.hgt_timeout)


# sensor_step's stages: where it stops for Python, after the prediction on a step with a GNSS fix (for the
# GNSS fusion), or when a detector found something (the high bits of what it returns, the low four: that
# detector's kernel's bits, or at STAGE_DONE the vertical check's flags)
STAGE_PREDICTED, STAGE_BARO_CHECK, STAGE_RANGE_CHECK, STAGE_FLOW_CHECK, STAGE_DONE = 1, 2, 3, 4, 5


@numba.njit(cache=True)
def sensor_step(s, t, noise, k, q_accel, start, gnss_due, baro_alt, baro_present, mag_field, mag_present, distance,
                rng_valid, flow_rad, quality, flow_present):
    """VehicleStack.estimate on a step where the IMU, barometer, magnetometer, rangefinder and flow sensor
    are due (and, with gnss_due, the GNSS receiver; nothing else), the readings measured: the IMU's sample and
    the prediction as imu_step, then Ekf.fuse_baro, Detectors.update_baro, Ekf.fuse_mag, Ekf.fuse_range,
    Detectors.update_range, Ekf.fuse_flow, Ekf.flow_usable, Ekf.flow_aided, Detectors.update_flow and
    Ekf.check_vertical_accel's kernel, in estimate's order. With gnss_due it returns STAGE_PREDICTED * 16
    after the prediction, for Python to fuse the fix (VehicleStack._fuse_gnss). A detector kernel that
    returns bits (an envelope grew, a bound crossed) stops it there and it returns stage * 16 + bits, so that
    Python handles them (Detectors.residual_done, before the flags are overwritten). Python then calls it
    again with ``start`` that stage to go on after it (``start`` 0: from the beginning); at the end it returns
    STAGE_DONE * 16 + the vertical check's flags."""
    n = s.pos.shape[0]
    init = s.initialised
    if start < STAGE_PREDICTED:
        _sample(s.mean_rates, s.force, noise[:, k, :], s.imu_bg, s.imu_ba, s.g_sigma, s.a_sigma, s.g_walk, s.a_walk,
                s.g_phi, s.a_phi, s.g_range, s.a_range, s.gyro, s.accel, s.g_turn_on, s.a_turn_on)
        s.held_gyro[:] = s.gyro
        s.held_accel[:] = s.accel
        predict(s.pos, s.vel, s.rot, s.bg, s.ba, s.cov, s.held_gyro, s.held_accel, s.dt, s.period, s.gravity,
                s.q_gyro, q_accel, s.q_gyro_bias, s.q_accel_bias, init, s.est_rates)
        if gnss_due:
            return STAGE_PREDICTED * 16
    if start < STAGE_BARO_CHECK:
        height, use = np.empty(n), np.empty(n, dtype=np.bool_)
        for v in range(n):
            height[v] = baro_alt[v] - s.baro_offset[v]
            use[v] = baro_present[v] and init[v]
        fuse_height(s.pos, s.vel, s.rot, s.bg, s.ba, s.cov, height, s.q_baro, s.baro_gate, use, s.innov,
                    s.innov_var, s.test_ratio, s.accepted, C_BARO, t, s.innov_t, s.last_hgt_fused)
        j = s.j_baro
        out = _residual_check(t, baro_present, init, s.innov[:, C_BARO], s.k_baro, s.baro_residual, s.det_off,
                              s.baro_bound, s.det_flags, s.attack_start, s.st_value[j], s.st_max[j],
                              s.st_max_before[j], s.st_top[j], s.st_grew)
        if out:
            return STAGE_BARO_CHECK * 16 + out
    if start < STAGE_RANGE_CHECK:
        use = np.empty(n, dtype=np.bool_)
        for v in range(n):
            use[v] = mag_present[v] and init[v]
        fuse_mag(s.pos, s.vel, s.rot, s.bg, s.ba, s.cov, mag_field, s.field_enu, s.q_mag, s.mag_gate, use, s.innov,
                 s.innov_var, s.test_ratio, s.accepted, C_MAG)
        height = np.empty(n)
        for v in range(n):
            height[v] = distance[v] * s.rot[v, 2, 2]
            use[v] = rng_valid[v] and height[v] < s.range_max_h and init[v]
        fuse_height(s.pos, s.vel, s.rot, s.bg, s.ba, s.cov, height, s.q_range, s.range_gate, use, s.innov,
                    s.innov_var, s.test_ratio, s.accepted, C_RANGE, t, s.innov_t, s.last_hgt_fused)
        j = s.j_range
        out = _range_check(t, rng_valid, init, distance, s.rot, s.pos, False, s.det_zero, s.range_max_h, s.k_range,
                           s.range_residual, s.det_off, s.range_bound, s.det_flags, s.attack_start, s.st_value[j],
                           s.st_max[j], s.st_max_before[j], s.st_top[j], s.st_grew)
        if out:
            return STAGE_RANGE_CHECK * 16 + out
    if start < STAGE_FLOW_CHECK:
        use = _flow_usable(quality, distance, rng_valid, s.range_max_h, init, np.empty(n, dtype=np.bool_))
        fuse_flow(s.pos, s.vel, s.rot, s.bg, s.ba, s.cov, flow_rad, distance, s.q_flow, s.flow_gate, use, s.innov,
                  s.innov_var, s.test_ratio, s.accepted, C_FLOW)
        used = _flow_usable(quality, distance, rng_valid, s.range_max_h, flow_present, np.empty(n, dtype=np.bool_))
        _mark_aided(t, used, init, s.accepted, C_FLOW, s.last_aiding)
        j = s.j_flow
        out = _flow_check(t, used, s.det_gnss_t, s.gnss_fresh, flow_rad, distance, s.rot, s.det_gnss_vel, s.k_flow,
                          s.flow_residual, s.det_off, s.flow_bound, s.det_flags, s.attack_start, s.st_value[j],
                          s.st_max[j], s.st_max_before[j], s.st_top[j], s.st_grew)
        if out:
            return STAGE_FLOW_CHECK * 16 + out
    return STAGE_DONE * 16 + _vertical_accel_check(
        t, s.innov, s.innov_var, s.innov_t, s.no_clipping, init, s.clip_counter, s.time_bad, s.time_good,
        s.last_hgt_fused, s.bad_acc, s.reset_out, s.fresh_out, s.clip_limit, s.test_lim, s.test_min, s.probation,
        s.reset_delay, s.hgt_timeout)


@numba.njit(cache=True)
def control_step(s, t, euler_stale, err_max):
    """VehicleStack.control on flat ground off the autopilot's ticks (err_max: the autopilot's xy_err_max),
    FlightMetrics.update and the referee's ground check; returns how many vehicles hit something
    (Referee.judge_hits says what)."""
    observe_wind(s.rot, s.held_accel, s.ba, s.pos, s.vel, s.thrust_cmd, s.mass, s.drag_linear, s.armed,
                 WIND_MIN_HEIGHT_M, s.wind_alpha, s.wind_estimate)
    stretch_time(s.t_start, s.p_ref, s.v_ref, s.pos, s.armed, s.mode, s.dt, err_max)
    sample_setpoints(t, s.t_start, s.duration, s.p0, s.v0, s.a0, s.alpha, s.beta, s.gamma, s.post_vel, s.p_ref,
                     s.v_ref, s.a_ref)
    if euler_stale:
        _euler_all(s.rot, s.euler)
    track(s.gain, s.mass, s.quad_gravity, s.drag_linear, s.limits, s.pos, s.vel, s.euler, s.est_rates, s.p_ref, s.v_ref,
          s.a_ref, s.yaw_ref, s.armed, s.integral, s.saturated, s.dt, s.wind_estimate, s.wrench)
    mix(s.wrench, s.params, s.thrust_cmd)
    crashed, thrust_cmd = s.crashed, s.thrust_cmd
    for v in range(crashed.shape[0]):  # a crashed vehicle stays down
        if crashed[v]:
            for j in range(thrust_cmd.shape[1]):
                thrust_cmd[v, j] = 0.0
    state = s.state
    _update(s.max_track, s.max_est, s.path, s.last, state[:, 0:3], s.pos, s.p_ref, s.armed, s.touchdown,
            s.initialised, s.limited_s, s.saturated, s.dt)
    return _ground_and_obstacles(state, s.mode, s.armed, crashed, s.kinds, s.geo, s.poly, s.nverts, s.radius,
                                 s.cos_tilt, s.hit_kind, s.hit_obstacle, s.tgrid, s.thdr)


@numba.njit(cache=True)
def dynamics_step(s, wind):
    """VehicleStack.advance's RK4 step (zuav.models.dynamics._step_dynamics) in the wind (N, 3)."""
    _step_dynamics(s.state, s.motors, s.thrust_cmd, wind, s.params, s.dt, s.landed, s.force, s.truth_rot,
                   s.mean_rates, s.ground_grid, s.ground_hdr)

"""The compiled fast paths of the one-vehicle step (issue #20) against the numpy code they replaced.

Each kernel must give the numbers the vectorised expression gave, to the bit, on random inputs with
NaNs, alarms and vehicles that sit out (the distributed and batch runtimes agree to the last bit, and a
detector's alarm time must not move). The references below are the replaced code, kept here only."""

from __future__ import annotations

import collections
import types

import numpy as np
import pytest

from zuav.models import detectors as det
from zuav.models import ekf_kernels
from zuav.models.estimator import C_BARO, C_GNSS_POS, C_GNSS_VEL, Ekf, EkfParams


def test_the_detectors_read_the_barometers_column_of_the_filter():
    assert det._C_BARO == C_BARO


class ReferenceStatistic:
    """Statistics.update as numpy expressions (the code before the kernel)."""

    def __init__(self, n: int) -> None:
        self.value, self.max = np.full(n, np.nan), np.full(n, -np.inf)
        self.max_before, self.top = np.full(n, -np.inf), np.full(n, -np.inf)
        self.envelope = [[] for _ in range(n)]

    def update(self, t, value, live, attack_start):
        v = np.where(live, value, -np.inf)
        np.copyto(self.value, value, where=live)
        np.maximum(self.max, v, out=self.max)
        before = t < attack_start
        np.maximum(self.max_before, np.where(before, v, -np.inf), out=self.max_before)
        known = np.isfinite(self.top)
        with np.errstate(invalid="ignore"):
            grew = ~before & live & np.isfinite(v) & (~known | (v > self.top + det.ENVELOPE_STEP
                                                                 * np.abs(np.where(known, self.top, 0.0))))
        for i in np.flatnonzero(grew):
            self.envelope[i].append([round(t, 6), float(v[i])])
            self.top[i] = v[i]


@pytest.mark.parametrize("seed", range(4))
def test_a_statistics_kernel_keeps_the_maxima_and_envelopes_of_the_numpy_expression(seed):
    rng = np.random.default_rng(seed)
    for _ in range(60):
        n = int(rng.integers(1, 6))
        ref, fast = ReferenceStatistic(n), det.Statistics(n)
        attack = np.where(rng.random(n) < 0.5, rng.uniform(0, 5, n), np.inf)
        for k in range(30):
            value = rng.normal(size=n) * rng.choice([1, 10, 100])
            value[rng.random(n) < 0.1] = np.nan
            value[rng.random(n) < 0.05] = np.inf
            live = rng.random(n) < 0.7
            ref.update(0.2 * k, value, live, attack)
            fast.update("cusum", 0.2 * k, value, live, attack)
        for a, b in ((ref.value, fast.value["cusum"]), (ref.max, fast.max["cusum"]),
                     (ref.max_before, fast.max_before["cusum"]), (ref.top, fast._env_max["cusum"])):
            assert np.array_equal(a, b, equal_nan=True)
        assert ref.envelope == fast.envelope["cusum"]


def _sum0(a):
    """The sum over the first axis, added in order (the detectors' order, whatever the batch's size)."""
    out = a[0].copy()
    for row in a[1:]:
        out += row
    return out


class ReferenceDetectors(det.Detectors):
    """Detectors.update_gnss as numpy expressions (the code before the kernels)."""

    def update_gnss(self, t, ekf, fix, used):
        p = self.params
        live = used & ekf.initialised
        if fix is not None:
            fresh = fix.present & (fix.fix_type >= 3)
            vel = np.stack([fix.vel_ned[:, 1], fix.vel_ned[:, 0], -fix.vel_ned[:, 2]], axis=1)
            self._gnss_vel = np.where(fresh[:, None], vel, self._gnss_vel)
            self._gnss_t = np.where(fresh, t, self._gnss_t)
            mean = _sum0(fix.cn0_dbhz.T) / fix.cn0_dbhz.shape[1]
            drop = self.nominal_cn0 - mean
            self.stats.update("cn0_drop", t, drop, fix.present, self.attack_start)
            self.stats.update("cn0_rise", t, -drop, fix.present, self.attack_start)
            self._alarm(fix.present & (drop >= p.cn0_drop_db), "cn0", t,
                        lambda i: f"mean C/N0 {mean[i]:.1f} dB-Hz, {drop[i]:.1f} dB below open sky")
            self._alarm(fix.present & (-drop >= p.cn0_rise_db), "cn0", t,
                        lambda i: f"mean C/N0 {mean[i]:.1f} dB-Hz, {-drop[i]:.1f} dB above open sky")
            self._alarm(fix.present & (fix.jamming_state >= 3), "jamming", t, "receiver jamming state critical")
            d = np.where(fresh, fix.time_s - t, np.nan)
            self._clock0 = np.where(np.isnan(self._clock0), d, self._clock0)
            jump, drift = np.abs(d - self._clock), np.abs(d - self._clock0)
            with np.errstate(invalid="ignore"):
                odd = fresh & ((jump > p.time_jump_s) | (drift > p.time_drift_s))
            self._alarm(odd, "gnss_time", t, lambda i: f"GNSS time {d[i]:+.4f} s off the local clock")
            self._clock = np.where(fresh, d, self._clock)
        if not live.any():
            return
        innov, var = ekf.innov[:, 0:6], np.maximum(ekf.innov_var[:, 0:6], 1e-12)
        z2 = innov * innov / var
        self._alarm(live & ~ekf.accepted[:, 0], "ekf_gate", t,
                    lambda i: f"GNSS position rejected (test ratio {ekf.test_ratio[i, 0:3].max():.1f})")
        self._alarm(ekf.gnss_pos_resets != self._resets, "ekf_reset", t, "position reset to GNSS after 7 s of rejection")
        self._resets = ekf.gnss_pos_resets.copy()
        slot = self._nis_count % p.nis_window
        rows = np.flatnonzero(live)
        self._nis[slot[rows], rows] = _sum0(z2[rows].T)
        self.nis_sum[rows] += self._nis[slot[rows], rows]
        self.nis_epochs[rows] += 1
        self._vinn[slot[rows], rows] = innov[rows, 3:5]
        self._vvar[slot[rows], rows] = var[rows, 3:5]
        self._nis_count[rows] += 1
        full = self._nis_count >= p.nis_window
        self.nis = np.where(full, _sum0(self._nis), 0.0)
        self.stats.update("nis_window", t, self.nis, live & full, self.attack_start)
        self._alarm(live & full & (self.nis > self.nis_threshold), "nis_window", t,
                    lambda i: f"windowed NIS {self.nis[i]:.0f} > {self.nis_threshold:.0f}")
        w = p.nis_window
        mean_v = _sum0(self._vinn) / w
        se = np.sqrt(_sum0(self._vvar) / w / w)
        bound = p.gnss_imu_z * se
        self.stats.update("gnss_imu", t, (np.abs(mean_v) / se).max(axis=1), live & full, self.attack_start)
        self._alarm(live & full & (np.abs(mean_v) > bound).any(axis=1), "gnss_imu", t,
                    lambda i: f"mean GNSS velocity innovation {np.round(mean_v[i], 2).tolist()} m/s beyond "
                              f"{np.round(bound[i], 2).tolist()}")
        cols = [0, 1, 3, 4]
        z = innov[:, cols] / np.sqrt(var[:, cols])
        k = p.cusum_kappa
        self.cusum_pos = np.where(live[:, None], np.maximum(0.0, self.cusum_pos + z - k), self.cusum_pos)
        self.cusum_neg = np.where(live[:, None], np.maximum(0.0, self.cusum_neg - z - k), self.cusum_neg)
        self.cusum = np.maximum(self.cusum_pos, self.cusum_neg).max(axis=1)
        self.stats.update("cusum", t, self.cusum, live, self.attack_start)
        self._alarm(live & (self.cusum > p.cusum_h), "cusum", t, lambda i: f"CUSUM {self.cusum[i]:.0f} > {p.cusum_h:g}")


def _same_state_alarms_and_statistics(ref, fast, state, statistics) -> int:
    """Assert the reference and the kernels left the same state arrays, alarms (times and list, in order)
    and statistics (latest, maxima, envelopes); return how many alarms were raised."""
    for name in state:
        assert np.array_equal(getattr(ref, name), getattr(fast, name), equal_nan=True), name
    for d in det.DETECTORS:
        assert np.array_equal(ref.first_alarm[d], fast.first_alarm[d], equal_nan=True), d
        assert np.array_equal(ref.first_alarm_after[d], fast.first_alarm_after[d], equal_nan=True), d
    assert ref.new_alarms == fast.new_alarms
    for s in statistics:
        assert np.array_equal(ref.stats.value[s], fast.stats.value[s], equal_nan=True), s
        assert np.array_equal(ref.stats.max[s], fast.stats.max[s], equal_nan=True), s
        assert np.array_equal(ref.stats.max_before[s], fast.stats.max_before[s], equal_nan=True), s
        assert ref.stats.envelope[s] == fast.stats.envelope[s], s
    return len(ref.new_alarms)


STATE = ("nis", "cusum", "cusum_pos", "cusum_neg", "_nis", "_vinn", "_vvar", "_clock", "_clock0", "_gnss_vel",
         "_gnss_t", "nis_sum", "nis_epochs", "_resets", "_nis_count")


@pytest.mark.parametrize("seed", range(4))
def test_the_gnss_detector_kernels_raise_the_alarms_of_the_numpy_expressions_at_the_same_times(seed):
    rng = np.random.default_rng(100 + seed)
    raised = 0
    for _ in range(40):
        n = int(rng.integers(1, 5))
        ref, fast = ReferenceDetectors(n, nominal_cn0_dbhz=42.0), det.Detectors(n, nominal_cn0_dbhz=42.0)
        attack = np.where(rng.random(n) < 0.5, rng.uniform(0, 3, n), np.inf)
        ref.attack_start[:] = fast.attack_start[:] = attack
        initialised = rng.random(n) < 0.9
        resets = np.zeros(n, dtype=np.int64)
        for k in range(40):
            t = 0.1 * k
            fix = types.SimpleNamespace(
                present=rng.random(n) < 0.9, fix_type=rng.choice([0, 2, 3, 3, 3], n), vel_ned=rng.normal(size=(n, 3)),
                cn0_dbhz=rng.normal(40, 5, (n, 8)), time_s=t + rng.normal(0, 1e-3, n) * (rng.random(n) < 0.2),
                jamming_state=rng.choice([1, 2, 3], n, p=[0.8, 0.15, 0.05]))
            resets = resets + (rng.random(n) < 0.05)
            ekf = types.SimpleNamespace(
                initialised=initialised, innov=rng.normal(size=(n, 13)) * rng.choice([0.5, 3, 30]),
                innov_var=rng.uniform(0.0, 2, (n, 13)), accepted=rng.random((n, 13)) < 0.9,
                test_ratio=rng.random((n, 13)), gnss_pos_resets=resets.copy())
            if rng.random() < 0.05:
                ekf.innov[0, 1] = np.nan
            used = rng.random(n) < 0.85
            epoch = None if rng.random() < 0.1 else fix
            ref.update_gnss(t, ekf, epoch, used)
            fast.update_gnss(t, ekf, epoch, used)
        raised += _same_state_alarms_and_statistics(ref, fast, STATE, det.STATISTICS)
    assert raised > 50  # the inputs do raise alarms: the comparison covers them


class ReferenceResiduals(det.Detectors):
    """Detectors.update_flow, update_baro and update_range as numpy expressions (the code before the kernels)."""

    def update_flow(self, t, dt, flow, distance, used, rot):
        p = self.params
        live = used & (t - self._gnss_t <= p.gnss_fresh_s)
        if not live.any():
            return
        v_flow = flow.flow_rad_s * distance[:, None]
        v_gnss = np.einsum("nji,nj->ni", rot, self._gnss_vel)[:, 0:2]
        k = min(dt / p.gnss_flow_tau_s, 1.0)
        self.flow_residual = np.where(live[:, None], self.flow_residual + k * (v_flow - v_gnss - self.flow_residual),
                                      self.flow_residual)
        off = np.linalg.norm(self.flow_residual, axis=1)
        self.stats.update("gnss_flow", t, off, live, self.attack_start)
        self._alarm(live & (off > p.gnss_flow_bound_m_s), "gnss_flow", t,
                    lambda i: f"flow and GNSS velocities differ by {off[i]:.2f} m/s")

    def update_baro(self, t, dt, ekf, used):
        p = self.params
        live = used & ekf.initialised
        if not live.any():
            return
        k = min(dt / p.baro_gnss_tau_s, 1.0)
        innov = ekf.innov[:, C_BARO]
        self.baro_residual = np.where(live, self.baro_residual + k * (innov - self.baro_residual), self.baro_residual)
        off = np.abs(self.baro_residual)
        self.stats.update("baro_gnss", t, off, live, self.attack_start)
        self._alarm(live & (off > p.baro_gnss_bound_m), "baro_gnss", t,
                    lambda i: f"barometer {self.baro_residual[i]:+.1f} m off the height GNSS holds")

    def update_range(self, t, dt, ekf, distance, valid, max_height_m, ground=None):
        p = self.params
        height = distance * ekf.rot[:, 2, 2]
        above = ekf.pos[:, 2] if ground is None else ekf.pos[:, 2] - ground
        live = valid & ekf.initialised & (above > max_height_m)
        if not live.any():
            return
        k = min(dt / p.range_gnss_tau_s, 1.0)
        r = above - height
        self.range_residual = np.where(live, self.range_residual + k * (r - self.range_residual), self.range_residual)
        off = np.abs(self.range_residual)
        self.stats.update("range_gnss", t, off, live, self.attack_start)
        self._alarm(live & (off > p.range_gnss_bound_m), "range_gnss", t,
                    lambda i: f"estimated height {self.range_residual[i]:+.1f} m off the rangefinder's")


def _rotations(rng, n):
    """n random rotation matrices (from normalised quaternions)."""
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    w, x, y, z = q.T
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], 1)


@pytest.mark.parametrize("seed", range(4))
def test_the_flow_baro_and_range_detector_kernels_keep_the_numpy_expressions(seed):
    rng = np.random.default_rng(200 + seed)
    raised = 0
    for _ in range(50):
        n = int(rng.integers(1, 6))
        ref, fast = ReferenceResiduals(n), det.Detectors(n)
        attack = np.where(rng.random(n) < 0.5, rng.uniform(0, 3, n), np.inf)
        ref.attack_start[:] = fast.attack_start[:] = attack
        scale = rng.choice([0.3, 3.0, 30.0])
        for k in range(40):
            t = 0.02 * k
            if rng.random() < 0.3:  # a GNSS velocity, sometimes long ago
                gv, gt = rng.normal(size=(n, 3)) * 3, np.where(rng.random(n) < 0.8, t, t - 5.0)
                ref._gnss_vel, ref._gnss_t = gv.copy(), gt.copy()
                fast._gnss_vel[:], fast._gnss_t[:] = gv, gt
            rot = _rotations(rng, n)
            pos = rng.normal(size=(n, 3)) * [5, 5, 10] + [0, 0, 8]
            innov = rng.normal(size=(n, 13)) * scale
            if rng.random() < 0.05:
                innov[0, C_BARO] = np.nan
            ekf = types.SimpleNamespace(initialised=rng.random(n) < 0.9, innov=innov, rot=rot, pos=pos)
            distance = rng.uniform(0.1, 20, n) + rng.normal(size=n) * scale
            valid, used = rng.random(n) < 0.85, rng.random(n) < 0.85
            ground = None if rng.random() < 0.5 else rng.normal(size=n)
            flow = types.SimpleNamespace(flow_rad_s=rng.normal(size=(n, 2)) * scale)
            for d in (ref, fast):
                d.update_baro(t, 0.02, ekf, used)
                d.update_range(t, 0.02, ekf, distance, valid, 5.0, ground)
                d.update_flow(t, 0.02, flow, distance, used, rot)
        raised += _same_state_alarms_and_statistics(ref, fast, ("flow_residual", "baro_residual", "range_residual"),
                                                    ("gnss_flow", "baro_gnss", "range_gnss"))
    assert raised > 50  # the inputs do raise alarms: the comparison covers them


class ReferenceEkf(Ekf):
    """Ekf.fuse_gnss as numpy expressions around the generic group fusion (the code before its kernel)."""

    def _h(self, entries):
        h = np.zeros((self.n, 3, ekf_kernels.NX))
        for row, col, val in entries:
            h[:, row, col] = val
        return h

    def _fuse(self, h, innov, var, gate, has_data, col0):
        ekf_kernels.fuse_group(self.pos, self.vel, self.rot, self.gyro_bias, self.accel_bias, self.cov, h,
                               np.ascontiguousarray(innov), np.ascontiguousarray(var), np.full(3, float(gate)),
                               has_data & self.initialised, self.innov, self.innov_var, self.test_ratio, self.accepted,
                               col0, np.array([0, 0, 1], np.int64))

    def fuse_gnss(self, pos_enu, vel_enu, eph, epv, sacc, has_fix, t):
        p, q = self.params, self.q
        k_pos, k_vel = q.gps_pos_correlation_inflation, q.gps_vel_correlation_inflation
        var_h = np.maximum(eph * k_pos, q.gps_pos_noise) ** 2
        var_v = np.maximum(epv * k_pos, q.gps_pos_noise) ** 2
        var_pos = np.stack([var_h, var_h, var_v], axis=1)
        self._fuse(self._h(((0, 0, 1.0), (1, 1, 1.0), (2, 2, 1.0))), pos_enu - self.pos, var_pos, p.gps_pos_gate,
                   has_fix, C_GNSS_POS)
        var_sh = np.maximum(sacc * k_vel, q.gps_vel_noise) ** 2
        var_vel = np.stack([var_sh, var_sh, var_sh * q.gps_vel_vert_scale ** 2], axis=1)
        self._fuse(self._h(((0, 3, 1.0), (1, 4, 1.0), (2, 5, 1.0))), vel_enu - self.vel, var_vel, p.gps_vel_gate,
                   has_fix, C_GNSS_VEL)
        live = has_fix & self.initialised
        for c in (C_GNSS_POS + 2, C_GNSS_VEL + 2):
            np.copyto(self.innov_t[:, c], t, where=live)
        np.copyto(self.last_hgt_fused_t, t, where=live & self.accepted[:, C_GNSS_POS + 2])
        pos_ok = live & self.accepted[:, C_GNSS_POS]
        vel_ok = live & self.accepted[:, C_GNSS_VEL]
        self.last_gnss_pos_fused_t[pos_ok] = t
        self.last_gnss_vel_fused_t[vel_ok] = t
        self.last_aiding_t[pos_ok | vel_ok] = t
        reset_pos = live & (t - self.last_gnss_pos_fused_t > p.reset_timeout_s)
        reset_vel = live & (t - self.last_gnss_vel_fused_t > p.reset_timeout_s)
        if reset_pos.any():
            self._reset_block(reset_pos, 0, pos_enu, var_pos, self.pos)
            self.gnss_pos_resets[reset_pos] += 1
            self.last_gnss_pos_fused_t[reset_pos] = t
        if reset_vel.any():
            self._reset_block(reset_vel, 3, vel_enu, var_vel, self.vel)
            self.gnss_vel_resets[reset_vel] += 1
            self.last_gnss_vel_fused_t[reset_vel] = t


EKF_STATE = ("pos", "vel", "rot", "gyro_bias", "accel_bias", "cov", "innov", "innov_var", "test_ratio", "accepted",
             "innov_t", "last_hgt_fused_t", "last_gnss_pos_fused_t", "last_gnss_vel_fused_t", "last_aiding_t",
             "gnss_pos_resets", "gnss_vel_resets")


@pytest.mark.parametrize("seed", range(4))
def test_the_gnss_fusion_kernel_keeps_the_numpy_fusion_rejections_and_resets(seed):
    rng = np.random.default_rng(300 + seed)
    resets = rejected = 0
    for _ in range(20):
        n = int(rng.integers(1, 5))
        params = [EkfParams(gps_pos_noise=float(rng.choice([0.0, 0.5])), gps_vel_noise=float(rng.uniform(0, 0.5)),
                            gps_vel_vert_scale=float(rng.choice([1.0, 1.5])),
                            gps_pos_correlation_inflation=float(rng.uniform(1, 3))) for _ in range(n)]
        ref, fast = ReferenceEkf(params, n, 0.1), Ekf(params, n, 0.1)
        init = rng.random(n) < 0.9
        for e in (ref, fast):
            e.initialised[:] = init
        drift = rng.normal(size=(n, 3)) * rng.choice([0.0, 0.3, 3.0, 3.0])  # a counterfeit that walks away: rejections
        for k in range(120):
            t = 0.1 * k
            for e in (ref, fast):
                e.predict(np.full((n, 3), 0.01), np.tile([0.0, 0.0, 9.80665], (n, 1)), 0.1)
            pos = rng.normal(size=(n, 3)) * 0.5 + drift * k
            vel = rng.normal(size=(n, 3)) * 0.2 + drift
            eph, epv, sacc = rng.uniform(0.3, 3, n), rng.uniform(0.5, 5, n), rng.uniform(0.1, 1, n)
            if rng.random() < 0.05:
                eph[0] = np.nan
            has_fix = rng.random(n) < 0.9
            for e in (ref, fast):
                e.fuse_gnss(pos.copy(), vel.copy(), eph, epv, sacc, has_fix, t)
            rejected += int((~ref.accepted[:, C_GNSS_POS] & init & has_fix).sum())
        for name in EKF_STATE:
            assert np.array_equal(getattr(ref, name), getattr(fast, name), equal_nan=True), name
        resets += int(ref.gnss_pos_resets.sum() + ref.gnss_vel_resets.sum())
    assert resets > 5 and rejected > 50  # the inputs do reach the gate and the 7-s reset


# -- the fused steps (zuav.runtime.stack_kernels) --------------------------------------------------------
def _fused_scenario(seed: int):
    """Four vehicles, missions across an obstacle field (one flies into a box, one into a moving pillar, the
    fourth above the rangefinder's aiding height, where the range detector compares)."""
    from zuav.scenario import Obstacle, Scenario, Vehicle

    rng = np.random.default_rng(seed)
    vehicles = [Vehicle(id=i + 1, start=[4.0 * i, 0.0, 0.0], takeoff_time_s=float(rng.uniform(0.0, 1.0)),
                        takeoff_alt_m=float(rng.uniform(2.0, 6.0)),
                        mission=[[4.0 * i + float(rng.uniform(-3, 3)), 25.0, 4.0 if i < 3 else 8.0],
                                 [4.0 * i, 40.0, 3.0 if i < 3 else 8.0]])
                for i in range(4)]
    return Scenario(name="fused", duration_s=60.0, seed=1000 + seed, vehicles=vehicles, obstacles=[
        Obstacle(center=[0.0, 12.0], shape="box", size_m=[3.0, 2.0], height_m=20.0),
        Obstacle(center=[4.0, 30.0], radius_m=1.0, height_m=20.0, path=[[0.0, 4.0, 30.0], [30.0, 4.0, 10.0]])])


def _stack_arrays(st) -> dict:
    out = {}
    for owner, obj in (("", st), ("ekf.", st.ekf), ("ap.", st.autopilot), ("metrics.", st.metrics),
                       ("referee.", st.referee), ("imu.", st.imu), ("detectors.", st.detectors),
                       ("stats.", st.detectors.stats), ("gnss.", st.gnss)):
        for name, value in vars(obj).items():
            if isinstance(value, np.ndarray) and owner + name != "_det_off":  # sensor_step's scratch
                out[owner + name] = value
    for name, per_vehicle in st.detectors.first_alarm.items():
        out[f"first_alarm.{name}"] = per_vehicle
    out["envelopes"] = np.array(repr(st.detectors.stats.envelope))
    return out


@pytest.mark.parametrize("seed", range(3))
def test_the_fused_steps_fly_the_models_methods_flight_to_the_bit(seed, monkeypatch):
    """The same scenario through the methods (the kernels switched off) and through the fused kernels, with
    commands, an IMU fault, barometer and rangefinder faults, a GNSS spoofer that drags one vehicle and a
    jammer that takes another's fix, obstacles hit and a terminated vehicle falling: every array of the
    stack, its filter, GNSS receiver and detectors, the detectors' envelopes, the events and crashes equal
    after every lockstep step."""
    import zuav.runtime.stack as stack_module
    from zuav.models.effects import Effects
    from zuav.runtime.stack import VehicleStack
    from zuav.runtime.stack_kernels import (STAGE_BARO_CHECK, STAGE_DONE, STAGE_FLOW_CHECK, STAGE_PREDICTED,
                                            STAGE_RANGE_CHECK, shared_arrays)

    scn = _fused_scenario(seed)
    ref, fast = VehicleStack(scn), VehicleStack(scn)
    ref._fused = False
    assert fast._fused
    rng = np.random.default_rng(seed)
    faulty, fault_from, fault_to = int(rng.integers(0, 4)), float(rng.uniform(5, 15)), float(rng.uniform(16, 25))
    quiet, faulted, imu_faulted = Effects.none(4), Effects.none(4), Effects.none(4)
    faulted.set_fault("baro", (faulty + 1) % 4, "stuck")
    faulted.set_fault("range", 3, "offset", value=4.0)
    # last: a sensor that has had a fault passes its samples through its fault state from then on, so the
    # steps that sample the IMU take the methods' path for the rest of the flight
    imu_faulted.set_fault("imu", faulty, "offset", value=0.05)
    # between them, RF: a counterfeit that drags vehicle (faulty + 2) % 4 off by 3 m/s, a jammer that takes
    # vehicle (faulty + 3) % 4's fix for a while
    rf = Effects.none(4)
    dragged, jammed = (faulty + 2) % 4, (faulty + 3) % 4
    rf.gnss_spoof_power_dbm[dragged] = -110.0
    rf.gnss_jam_power_dbm[jammed] = -80.0
    stops = collections.Counter()  # (stage, bits) sensor_step returned: the stages it handed to Python
    real = stack_module.sensor_step

    def counted(*args):
        out = real(*args)
        stops[out >> 4] += 1
        return out

    monkeypatch.setattr(stack_module, "sensor_step", counted)
    for st in (ref, fast):  # as if attacked from then: the detectors' envelopes grow (sensor_step stops for them)
        st.detectors.attack_start[:] = fault_from
    steps = 0
    while ref.t < scn.duration_s:
        t = ref.t
        if abs(t - 8.0) < 1e-9:
            for st in (ref, fast):
                st.autopilot.command(2, t, "speed", speed=9.0)  # the autopilot's parameters change in flight
                st.autopilot.command(1, t, "hold")
        if abs(t - 14.0) < 1e-9:
            for st in (ref, fast):
                st.autopilot.command(1, t, "terminate")  # it falls and hits the ground
                st.autopilot.command(3, t, "land")
        effects = faulted if fault_from <= t < fault_to else imu_faulted if 40.0 <= t < 45.0 else quiet
        if 28.0 <= t < 36.0:
            rf.gnss_spoof_pos_offset_enu[dragged] = [3.0 * (t - 28.0), 0.0, 0.0]
            rf.gnss_jam_power_dbm[jammed] = -80.0 if t < 31.0 else -np.inf
            effects = rf
        for st in (ref, fast):
            st.judge_vehicles()
            st.run(10, effects)
        steps += 10
        a, b = _stack_arrays(ref), _stack_arrays(fast)
        for name in a:
            assert np.array_equal(a[name], b[name], equal_nan=a[name].dtype.kind in "fc"), (name, t)
        assert [(e.t, e.vehicle, e.kind, e.detail) for e in ref.autopilot.events] == \
               [(e.t, e.vehicle, e.kind, e.detail) for e in fast.autopilot.events], t
        assert ref.referee.crash == fast.referee.crash and ref.referee.collisions == fast.referee.collisions
    # what the flights exercised: obstacles hit (found by control_step), a height reset and alarms (the
    # vertical-acceleration check in imu_step and sensor_step, the residual detectors sensor_step hands to
    # Python), the autopilot's parameters changed
    kinds = {e.kind for e in fast.autopilot.events}
    alarms = {e.detail.split(":")[0] for e in fast.autopilot.events if e.kind == "alarm"}
    assert {"baro_gnss", "range_gnss"} <= alarms, alarms
    assert {STAGE_PREDICTED, STAGE_BARO_CHECK, STAGE_RANGE_CHECK, STAGE_FLOW_CHECK, STAGE_DONE} <= set(stops), stops
    assert {"cn0", "ekf_gate"} & alarms, alarms  # the GNSS detectors, in the steps sensor_step hands the fix to Python
    assert any(fast.detectors.stats.envelope["baro_gnss"]), "no envelope grew"
    assert any(c and c["with"].startswith("obstacle/") for c in fast.referee.crash), fast.referee.crash
    assert {"crashed", "height_reset", "alarm", "speed"} <= kinds, kinds
    assert fast._arrays is not None and ref._arrays is None
    assert shared_arrays(fast, fast._arrays) == []  # the kernels still hold the stack's own arrays


def test_an_edited_kernel_module_drops_every_cached_kernel_index(tmp_path):
    """zuav._kernel_cache: numba checks a cached kernel against its own file only, so an edit of a callee in
    another module must drop the callers' cache too. A copy of the package, its cache made, one module
    touched: every index is gone; untouched, they stay."""
    import os
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    import zuav
    from zuav import _kernel_cache

    src = Path(zuav.__file__).parent
    runtime_kernels = sorted(p.name for p in (src / "runtime").glob("*.py") if "njit" in p.read_text())
    assert runtime_kernels == sorted(_kernel_cache.RUNTIME_KERNEL_MODULES)
    pkg = tmp_path / "zuav"
    shutil.copytree(src, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    probe = ("import numpy as np; from zuav.runtime.metrics import _consistency; "
             "_consistency(np.zeros((1, 3)), np.ones((1, 3)), np.eye(3)[None], np.ones(1, bool), np.zeros(1), "
             "np.zeros(1, np.int64))")
    env = os.environ | {"PYTHONPATH": str(tmp_path)}
    env.pop("NUMBA_CACHE_DIR", None)

    def run() -> list[str]:
        subprocess.run([sys.executable, "-c", probe], check=True, env=env, cwd=tmp_path, timeout=300)
        return sorted(p.name for p in pkg.rglob("*.nbi"))

    made = run()
    assert any("_consistency" in n for n in made), made
    assert run() == made  # nothing changed: the cache stays
    callee = pkg / "models" / "frames.py"
    callee.write_text(callee.read_text() + "\n")  # an edit elsewhere than the kernel that ran
    subprocess.run([sys.executable, "-c", "import zuav"], check=True, env=env, cwd=tmp_path, timeout=120)
    assert sorted(p.name for p in pkg.rglob("*.nbi")) == []


class _ReferenceAttackLog:
    """AttackLog.update as it was, one (vehicle, attacker, kind) key at a time (the reference for the masks)."""

    def __init__(self, n: int) -> None:
        self.intervals: list[list[dict]] = [[] for _ in range(n)]
        self._open: dict = {}

    def update(self, t, sources) -> None:
        now = set()
        for name, kind, reached in sources:
            for i in np.flatnonzero(reached):
                key = (int(i), name, kind)
                now.add(key)
                if key not in self._open:
                    rec = {"attacker": name, "kind": kind, "start_s": round(t, 6), "end_s": None}
                    self._open[key] = rec
                    self.intervals[int(i)].append(rec)
        for key in [k for k in self._open if k not in now]:
            self._open.pop(key)["end_s"] = round(t, 6)


@pytest.mark.parametrize("seed", range(4))
def test_the_attack_log_by_masks_keeps_the_intervals_of_the_per_vehicle_loop(seed):
    """Random emissions switching on and off over random vehicles, the same source twice in a step, sources
    that vanish: the same intervals per vehicle, in the same order, and the same 'open'."""
    from zuav.runtime.metrics import AttackLog

    rng = np.random.default_rng(500 + seed)
    opened = closed = 0
    for _ in range(30):
        n = int(rng.integers(1, 8))
        ref, fast = _ReferenceAttackLog(n), AttackLog(n)
        for step in range(int(rng.integers(1, 40))):
            t = 0.04 * step
            sources = []
            for _ in range(int(rng.integers(0, 5))):
                name, kind = f"a{int(rng.integers(0, 3))}", ("gnss", "rf", "acoustic")[int(rng.integers(0, 3))]
                sources.append((name, kind, rng.random(n) < rng.uniform(0.0, 1.0)))
            ref.update(t, sources)
            fast.update(t, sources)
            assert fast.intervals == ref.intervals, (step, sources)
            assert fast.open == bool(ref._open)
        opened += sum(len(x) for x in ref.intervals)
        closed += sum(r["end_s"] is not None for x in ref.intervals for r in x)
    assert opened > 200 and closed > 100, (opened, closed)

"""Compiled kernels of the error-state EKF (see zuav.models.estimator for the model and its sources).

Error state (15): 0..2 position, 3..5 velocity (world ENU), 6..8 attitude error as a world-frame small
angle (R_true = Exp(dtheta) R_est), 9..11 gyro bias, 12..14 accelerometer bias (body FLU).
Every kernel loops over vehicles; one vehicle's arithmetic never depends on another's, so a batch of
N gives bit-for-bit the numbers of N single-vehicle runs.
"""

from __future__ import annotations

import math

import numba
import numpy as np

NX = 15
IP, IV, IA, IBG, IBA = 0, 3, 6, 9, 12


@numba.njit(cache=True)
def _so3_exp(wx, wy, wz, out):
    """Rodrigues' formula: out = Exp([w]x)."""
    th2 = wx * wx + wy * wy + wz * wz
    th = math.sqrt(th2)
    if th < 1e-9:
        a = 1.0 - th2 / 6.0
        b = 0.5 - th2 / 24.0
    else:
        a = math.sin(th) / th
        b = (1.0 - math.cos(th)) / th2
    out[0, 0] = 1.0 - b * (wy * wy + wz * wz)
    out[0, 1] = -a * wz + b * wx * wy
    out[0, 2] = a * wy + b * wx * wz
    out[1, 0] = a * wz + b * wx * wy
    out[1, 1] = 1.0 - b * (wx * wx + wz * wz)
    out[1, 2] = -a * wx + b * wy * wz
    out[2, 0] = -a * wy + b * wx * wz
    out[2, 1] = a * wx + b * wy * wz
    out[2, 2] = 1.0 - b * (wx * wx + wy * wy)


@numba.njit(cache=True)
def _orthonormalise(r):
    """Gram-Schmidt on the columns of r, in place (keeps R a rotation against rounding drift)."""
    n0 = math.sqrt(r[0, 0] ** 2 + r[1, 0] ** 2 + r[2, 0] ** 2)
    for i in range(3):
        r[i, 0] /= n0
    d = r[0, 0] * r[0, 1] + r[1, 0] * r[1, 1] + r[2, 0] * r[2, 1]
    for i in range(3):
        r[i, 1] -= d * r[i, 0]
    n1 = math.sqrt(r[0, 1] ** 2 + r[1, 1] ** 2 + r[2, 1] ** 2)
    for i in range(3):
        r[i, 1] /= n1
    r[0, 2] = r[1, 0] * r[2, 1] - r[2, 0] * r[1, 1]
    r[1, 2] = r[2, 0] * r[0, 1] - r[0, 0] * r[2, 1]
    r[2, 2] = r[0, 0] * r[1, 1] - r[1, 0] * r[0, 1]


@numba.njit(cache=True)
def predict(pos, vel, rot, bg, ba, cov, gyro, accel, dt, period, gravity, q_gyro, q_accel, q_gyro_bias, q_accel_bias,
            active, rates):
    """Strapdown propagation and covariance prediction over dt for vehicles with active[v]; rates, every
    vehicle's bias-corrected gyro (gyro - bg)."""
    n = pos.shape[0]
    for v in range(n):
        for i in range(3):
            rates[v, i] = gyro[v, i] - bg[v, i]
    dr = np.empty((3, 3))
    rn = np.empty((3, 3))
    m = np.empty((NX, NX))
    s = np.empty((3, 3))
    for v in range(n):
        if not active[v]:
            continue
        r = rot[v]
        p = cov[v]
        wx = gyro[v, 0] - bg[v, 0]
        wy = gyro[v, 1] - bg[v, 1]
        wz = gyro[v, 2] - bg[v, 2]
        fx = accel[v, 0] - ba[v, 0]
        fy = accel[v, 1] - ba[v, 1]
        fz = accel[v, 2] - ba[v, 2]
        # specific force in world frame
        fw0 = r[0, 0] * fx + r[0, 1] * fy + r[0, 2] * fz
        fw1 = r[1, 0] * fx + r[1, 1] * fy + r[1, 2] * fz
        fw2 = r[2, 0] * fx + r[2, 1] * fy + r[2, 2] * fz
        a0, a1, a2 = fw0, fw1, fw2 - gravity
        pos[v, 0] += vel[v, 0] * dt + 0.5 * a0 * dt * dt
        pos[v, 1] += vel[v, 1] * dt + 0.5 * a1 * dt * dt
        pos[v, 2] += vel[v, 2] * dt + 0.5 * a2 * dt * dt
        vel[v, 0] += a0 * dt
        vel[v, 1] += a1 * dt
        vel[v, 2] += a2 * dt
        # skew matrix S = [R f]x
        s[0, 0] = 0.0
        s[0, 1] = -fw2
        s[0, 2] = fw1
        s[1, 0] = fw2
        s[1, 1] = 0.0
        s[1, 2] = -fw0
        s[2, 0] = -fw1
        s[2, 1] = fw0
        s[2, 2] = 0.0
        # M = F P with F = I + A dt; A: dp' = dv, dv' = -S dth - R dba, dth' = -R dbg
        for j in range(NX):
            for i in range(NX):
                m[i, j] = p[i, j]
            for i in range(3):
                m[IP + i, j] += dt * p[IV + i, j]
                acc_v = 0.0
                acc_a = 0.0
                for k in range(3):
                    acc_v -= s[i, k] * p[IA + k, j] + r[i, k] * p[IBA + k, j]
                    acc_a -= r[i, k] * p[IBG + k, j]
                m[IV + i, j] += dt * acc_v
                m[IA + i, j] += dt * acc_a
        # P = M F^T = M + dt M A^T
        for i in range(NX):
            for j in range(NX):
                p[i, j] = m[i, j]
            for j in range(3):
                p[i, IP + j] += dt * m[i, IV + j]
                acc_v = 0.0
                acc_a = 0.0
                for k in range(3):
                    acc_v -= m[i, IA + k] * s[j, k] + m[i, IBA + k] * r[j, k]
                    acc_a -= m[i, IBG + k] * r[j, k]
                p[i, IV + j] += dt * acc_v
                p[i, IA + j] += dt * acc_a
        # process noise: PX4 EKF2 adds (sigma * T)^2 per prediction at its filter period T
        # (EKF2_PREDICT_US), i.e. sigma^2 T per second; added here as sigma^2 T dt per step of dt so the
        # per-second growth is EKF2's at any IMU rate (../shared/reference/wind-contact-ekf.md §4.2)
        qv = q_accel[v] * q_accel[v] * period * dt  # each vehicle's own noises (N,)
        qa = q_gyro[v] * q_gyro[v] * period * dt
        qbg = q_gyro_bias[v] * q_gyro_bias[v] * period * dt
        qba = q_accel_bias[v] * q_accel_bias[v] * period * dt
        for i in range(3):
            p[IV + i, IV + i] += qv
            p[IA + i, IA + i] += qa
            p[IBG + i, IBG + i] += qbg
            p[IBA + i, IBA + i] += qba
        for i in range(NX):
            for j in range(i + 1, NX):
                x = 0.5 * (p[i, j] + p[j, i])
                p[i, j] = x
                p[j, i] = x
        # attitude: R <- R Exp(w dt)
        _so3_exp(wx * dt, wy * dt, wz * dt, dr)
        for i in range(3):
            for j in range(3):
                rn[i, j] = r[i, 0] * dr[0, j] + r[i, 1] * dr[1, j] + r[i, 2] * dr[2, j]
        _orthonormalise(rn)
        for i in range(3):
            for j in range(3):
                r[i, j] = rn[i, j]


@numba.njit(cache=True)
def _nonzeros(h, nz):
    """Indices of the non-zero entries of an observation row (rows here touch at most a few states)."""
    count = 0
    for j in range(NX):
        if h[j] != 0.0:
            nz[count] = j
            count += 1
    return count


@numba.njit(cache=True)
def _fuse_scalar(p, dx, h, innov, var_r, ph, nz, count):
    """Sequential scalar Kalman update of error dx and covariance p; returns the innovation variance."""
    for i in range(NX):
        acc = 0.0
        for c in range(count):
            j = nz[c]
            acc += p[i, j] * h[j]
        ph[i] = acc
    s = var_r
    resid = innov
    for c in range(count):
        j = nz[c]
        s += h[j] * ph[j]
        resid -= h[j] * dx[j]
    inv_s = 1.0 / s
    for i in range(NX):
        dx[i] += ph[i] * inv_s * resid
    # P <- P - ph ph^T / s, symmetric: compute the upper triangle and mirror it
    for i in range(NX):
        ki = ph[i] * inv_s
        for j in range(i, NX):
            x = p[i, j] - ki * ph[j]
            p[i, j] = x
            p[j, i] = x
    return s


@numba.njit(cache=True)
def _innovation_variance(p, h, var_r, nz, count):
    s = var_r
    for a in range(count):
        i = nz[a]
        for b in range(count):
            j = nz[b]
            s += h[i] * p[i, j] * h[j]
    return s


@numba.njit(cache=True)
def _inject(v, dx, pos, vel, rot, bg, ba):
    dr = np.empty((3, 3))
    rn = np.empty((3, 3))
    for i in range(3):
        pos[v, i] += dx[IP + i]
        vel[v, i] += dx[IV + i]
        bg[v, i] += dx[IBG + i]
        ba[v, i] += dx[IBA + i]
    _so3_exp(dx[IA], dx[IA + 1], dx[IA + 2], dr)
    r = rot[v]
    for i in range(3):
        for j in range(3):
            rn[i, j] = dr[i, 0] * r[0, j] + dr[i, 1] * r[1, j] + dr[i, 2] * r[2, j]
    _orthonormalise(rn)
    for i in range(3):
        for j in range(3):
            r[i, j] = rn[i, j]


@numba.njit(cache=True)
def fuse_group(pos, vel, rot, bg, ba, cov, h_rows, innov, var_r, gate, has_data,
               out_innov, out_var, out_ratio, out_accepted, col0, groups):
    """Gate and fuse a set of scalar measurements per vehicle.

    h_rows (N, M, 15), innov (N, M) innovations at the current estimate, var_r (N, M) measurement
    variances, gate (M,) gates in standard deviations, groups (M,) group ids: all measurements of a
    group are accepted or rejected together, on the largest test ratio innov^2 / (gate^2 var) (PX4
    EKF2). Writes innovations, variances, ratios and acceptance into columns col0.. of the outputs.
    """
    n = pos.shape[0]
    nm = innov.shape[1]
    dx = np.zeros(NX)
    ph = np.zeros(NX)
    ratio = np.zeros(nm)
    nz = np.zeros((nm, NX), dtype=np.int64)
    counts = np.zeros(nm, dtype=np.int64)
    for v in range(n):
        if not has_data[v]:
            continue
        p = cov[v]
        for k in range(nm):
            counts[k] = _nonzeros(h_rows[v, k], nz[k])
            s = _innovation_variance(p, h_rows[v, k], var_r[v, k], nz[k], counts[k])
            ratio[k] = innov[v, k] ** 2 / (gate[k] ** 2 * s)
            out_innov[v, col0 + k] = innov[v, k]
            out_var[v, col0 + k] = s
            out_ratio[v, col0 + k] = ratio[k]
        for i in range(NX):
            dx[i] = 0.0
        fused = False
        for k in range(nm):
            worst = 0.0
            for k2 in range(nm):
                if groups[k2] == groups[k] and ratio[k2] > worst:
                    worst = ratio[k2]
            ok = worst <= 1.0
            out_accepted[v, col0 + k] = ok
            if ok:
                _fuse_scalar(p, dx, h_rows[v, k], innov[v, k], var_r[v, k], ph, nz[k], counts[k])
                fused = True
        if fused:
            for i in range(NX):
                if p[i, i] < 1e-12:
                    p[i, i] = 1e-12
            _inject(v, dx, pos, vel, rot, bg, ba)


# -- one aiding source each: its observation rows built per vehicle and fused in the same call ----------
@numba.njit(cache=True)
def fuse_mag(pos, vel, rot, bg, ba, cov, mag_body, field, noise, gate, use,
             out_innov, out_var, out_ratio, out_accepted, col0):
    """Three-axis magnetometer against the Earth field m (zuav.models.estimator.Ekf.fuse_mag): predicted
    h = R^T m, dh/dtheta = R^T [m]x; noise (N,) its standard deviation; one gate for the three axes,
    each accepted on its own."""
    n = pos.shape[0]
    h = np.zeros((n, 3, NX))
    innov = np.zeros((n, 3))
    var = np.zeros((n, 3))
    skew = np.array([[0.0, -field[2], field[1]], [field[2], 0.0, -field[0]], [-field[1], field[0], 0.0]])
    for v in range(n):
        if not use[v]:
            continue
        r = rot[v]
        for i in range(3):
            for j in range(3):
                h[v, i, IA + j] = r[0, i] * skew[0, j] + r[1, i] * skew[1, j] + r[2, i] * skew[2, j]
            innov[v, i] = mag_body[v, i] - (r[0, i] * field[0] + r[1, i] * field[1] + r[2, i] * field[2])
            var[v, i] = noise[v] * noise[v]
    fuse_group(pos, vel, rot, bg, ba, cov, h, innov, var, np.full(3, gate), use, out_innov, out_var, out_ratio,
               out_accepted, col0, np.zeros(3, dtype=np.int64))


@numba.njit(cache=True)
def fuse_flow(pos, vel, rot, bg, ba, cov, flow, distance, noise, gate, use,
              out_innov, out_var, out_ratio, out_accepted, col0):
    """Translational optical flow (R^T v)_xy / d at the rangefinder's distance d (Ekf.fuse_flow); noise
    (N,) rad/s; the two axes accepted together or not at all."""
    n = pos.shape[0]
    h = np.zeros((n, 2, NX))
    innov = np.zeros((n, 2))
    var = np.zeros((n, 2))
    for v in range(n):
        if not use[v]:
            continue
        r = rot[v]
        d = distance[v]
        for a in range(2):
            v_body = r[0, a] * vel[v, 0] + r[1, a] * vel[v, 1] + r[2, a] * vel[v, 2]
            innov[v, a] = flow[v, a] - v_body / d
            for j in range(3):
                h[v, a, IV + j] = r[j, a] / d
            var[v, a] = noise[v] * noise[v]
    fuse_group(pos, vel, rot, bg, ba, cov, h, innov, var, np.full(2, gate), use, out_innov, out_var, out_ratio,
               out_accepted, col0, np.zeros(2, dtype=np.int64))


@numba.njit(cache=True)
def fuse_height(pos, vel, rot, bg, ba, cov, height, noise, gate, use, out_innov, out_var, out_ratio, out_accepted,
                col0, t, innov_t, last_hgt_fused_t):
    """A height measurement (ENU up, m) of the position's z (barometer, rangefinder); noise (N,) m. Marks
    when the source was heard and, where accepted, when a height was fused (EKF2's height timeouts)."""
    n = pos.shape[0]
    h = np.zeros((n, 1, NX))
    innov = np.zeros((n, 1))
    var = np.zeros((n, 1))
    for v in range(n):
        h[v, 0, IP + 2] = 1.0
        if use[v]:
            innov[v, 0] = height[v] - pos[v, 2]
            var[v, 0] = noise[v] * noise[v]
    fuse_group(pos, vel, rot, bg, ba, cov, h, innov, var, np.full(1, gate), use, out_innov, out_var, out_ratio,
               out_accepted, col0, np.zeros(1, dtype=np.int64))
    for v in range(n):
        if use[v]:
            innov_t[v, col0] = t
            if out_accepted[v, col0]:
                last_hgt_fused_t[v] = t


@numba.njit(cache=True)
def _nan_max(a, b):
    """np.maximum of two floats: a NaN on either side wins."""
    if a != a:
        return a
    if b != b:
        return b
    return a if a >= b else b


@numba.njit(cache=True)
def fuse_gnss(pos, vel, rot, bg, ba, cov, pos_meas, vel_meas, eph, epv, sacc, has_fix, initialised, k_pos, k_vel,
              pos_noise, vel_noise, vert_scale, pos_gate, vel_gate, out_innov, out_var, out_ratio, out_accepted,
              col_pos, col_vel, t, reset_timeout, innov_t, last_hgt_fused_t, last_pos_t, last_vel_t, last_aiding_t,
              var_pos, var_vel, reset_pos, reset_vel):
    """GNSS position, then velocity (ENU; zuav.models.estimator.Ekf.fuse_gnss): variances max(e k, noise)²,
    the horizontal pair of each gated together and the vertical on its own; the velocity innovation is
    taken after the position's update. Marks when each was heard and fused, and which vehicles are due a
    reset to GNSS after reset_timeout of rejection (reset_pos, reset_vel; returns bit 0 / bit 1 if any)."""
    n = pos.shape[0]
    use = np.empty(n, dtype=np.bool_)
    h = np.zeros((n, 3, NX))
    innov = np.zeros((n, 3))
    groups = np.array([0, 0, 1], dtype=np.int64)
    for v in range(n):
        use[v] = has_fix[v] and initialised[v]
        s = _nan_max(eph[v] * k_pos[v], pos_noise[v])
        var_pos[v, 0] = var_pos[v, 1] = s * s
        s = _nan_max(epv[v] * k_pos[v], pos_noise[v])
        var_pos[v, 2] = s * s
        for i in range(3):
            h[v, i, IP + i] = 1.0
            innov[v, i] = pos_meas[v, i] - pos[v, i]
    fuse_group(pos, vel, rot, bg, ba, cov, h, innov, var_pos, np.full(3, pos_gate), use, out_innov, out_var,
               out_ratio, out_accepted, col_pos, groups)
    h[:] = 0.0
    for v in range(n):
        s = _nan_max(sacc[v] * k_vel[v], vel_noise[v])
        s = s * s
        var_vel[v, 0] = var_vel[v, 1] = s
        var_vel[v, 2] = s * (vert_scale[v] * vert_scale[v])
        for i in range(3):
            h[v, i, IV + i] = 1.0
            innov[v, i] = vel_meas[v, i] - vel[v, i]
    fuse_group(pos, vel, rot, bg, ba, cov, h, innov, var_vel, np.full(3, vel_gate), use, out_innov, out_var,
               out_ratio, out_accepted, col_vel, groups)
    due = 0
    for v in range(n):
        reset_pos[v] = reset_vel[v] = False
        if not use[v]:
            continue
        innov_t[v, col_pos + 2] = t
        innov_t[v, col_vel + 2] = t
        if out_accepted[v, col_pos + 2]:  # the GNSS height was fused
            last_hgt_fused_t[v] = t
        if out_accepted[v, col_pos]:
            last_pos_t[v] = t
        if out_accepted[v, col_vel]:
            last_vel_t[v] = t
        if out_accepted[v, col_pos] or out_accepted[v, col_vel]:
            last_aiding_t[v] = t
        reset_pos[v] = t - last_pos_t[v] > reset_timeout
        reset_vel[v] = t - last_vel_t[v] > reset_timeout
        if reset_pos[v]:
            due |= 1
        if reset_vel[v]:
            due |= 2
    return due

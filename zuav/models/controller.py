"""LQR trajectory tracking on the hover linearisation, with feed-forward and rotor saturation.

The 12-state model (zuav.models.dynamics) linearised at hover, written in the *heading frame* (world
axes rotated by the current yaw, so one gain serves every heading)::

    p' = v,  eta' = w,  v' = [g pitch, -g roll, dF/m] - (kdv/m) v,  w' = (tau - kdw w) / I

The gain K = R^-1 B^T X comes from the continuous algebraic Riccati equation (SciPy). The tracking law
is u = u_ff + K (x_ref - x): the planned velocity enters x_ref, and the planned acceleration gives the
feed-forward collective thrust and the reference roll and pitch through the force the vehicle must
produce, m (a_ref + g e_z) + kdv v_ref. The resulting wrench is mixed to rotor thrusts and saturated
(zuav.models.dynamics.mix).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import scipy.linalg

from zuav.models.dynamics import QuadrotorParams


@dataclass(frozen=True)
class LqrWeights:
    """Bryson's rule: each weight is 1 / (largest acceptable value)^2. [D] tuned for the default vehicle."""

    position_m: float = 0.2
    altitude_m: float = 0.15
    tilt_rad: float = 0.3
    yaw_rad: float = 0.3
    velocity_m_s: float = 0.5
    vertical_velocity_m_s: float = 0.5
    rate_rad_s: float = 2.0
    yaw_rate_rad_s: float = 2.0
    thrust_n: float = 4.0
    torque_nm: float = 0.15
    yaw_torque_nm: float = 0.05


def hover_linearisation(params: QuadrotorParams) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the 12-state model at hover, inputs [dF, tau_x, tau_y, tau_z]."""
    g, m = params.gravity, params.mass
    a = np.zeros((12, 12))
    b = np.zeros((12, 4))
    a[0:3, 6:9] = np.eye(3)
    a[3:6, 9:12] = np.eye(3)
    a[6, 4] = g
    a[7, 3] = -g
    a[6:9, 6:9] = -params.drag_linear / m * np.eye(3)
    inertia = np.array([params.ixx, params.iyy, params.izz])
    a[9:12, 9:12] = -np.diag(params.drag_angular / inertia)
    b[8, 0] = 1.0 / m
    b[9:12, 1:4] = np.diag(1.0 / inertia)
    return a, b


def lqr_gain(params: QuadrotorParams, weights: LqrWeights = LqrWeights()) -> np.ndarray:
    """4x12 gain K of the continuous-time LQR."""
    w = weights
    qd = np.array([w.position_m, w.position_m, w.altitude_m, w.tilt_rad, w.tilt_rad, w.yaw_rad,
                   w.velocity_m_s, w.velocity_m_s, w.vertical_velocity_m_s,
                   w.rate_rad_s, w.rate_rad_s, w.yaw_rate_rad_s])
    rd = np.array([w.thrust_n, w.torque_nm, w.torque_nm, w.yaw_torque_nm])
    q = np.diag(1.0 / qd ** 2)
    r = np.diag(1.0 / rd ** 2)
    a, b = hover_linearisation(params)
    x = scipy.linalg.solve_continuous_are(a, b, q, r)
    return np.linalg.solve(r, b.T @ x)


@dataclass(frozen=True)
class TrackingLimits:
    """Saturation of the tracking errors, so a far-away reference (a new goal, a reset estimate) is
    approached at a bounded speed and tilt instead of with a full-authority step. [D], in the spirit of
    PX4's MPC_XY_VEL_MAX (12 m/s) and MPC_TILTMAX_AIR (45 deg)."""

    position_h_m: float = 3.0  # with this LQR's gains, ~5 m/s of approach speed
    position_v_m: float = 2.0
    tilt_max_rad: float = math.radians(45.0)  # PX4 MPC_TILTMAX_AIR: the total tilt the controller may command
    tilt_demand_rad: float = math.radians(30.0)  # [D] of which the position/velocity errors may ask for at most
    vertical_force_n: float = 6.0  # collective thrust the altitude errors may add or remove
    # Velocity-loop integral (PX4's), which holds station against a steady disturbance such as wind drag
    integral_xy: float = 0.4  # (m/s^2) per (m/s s), PX4 MPC_XY_VEL_I_ACC
    integral_z: float = 2.0  # PX4 MPC_Z_VEL_I_ACC
    integral_z_max: float = 9.80665  # m/s^2: PX4 clamps the vertical integral to +-g
    position_gain_xy: float = 0.95  # (m/s)/m, PX4 MPC_XY_P: position error into the velocity setpoint
    position_gain_z: float = 1.0  # PX4 MPC_Z_P
    wind_observer_tau_s: float = 0.5  # [D] low-pass of the wind estimate: faster than Dryden gusts at low height

    def as_array(self) -> np.ndarray:
        return np.array([self.position_h_m, self.position_v_m, self.tilt_max_rad, self.tilt_demand_rad,
                         self.vertical_force_n, self.integral_xy, self.integral_z, self.integral_z_max,
                         self.position_gain_xy, self.position_gain_z])


@numba.njit(cache=True)
def _clip_norm2(e, i, limit):
    n = math.sqrt(e[i] * e[i] + e[i + 1] * e[i + 1])
    if n > limit:
        e[i] *= limit / n
        e[i + 1] *= limit / n


WIND_ESTIMATE_MAX_M_S = 20.0  # [D] twice the default vehicle's ~9.8 m/s hold limit


@numba.njit(cache=True)
def observe_wind(rot, specific_force, accel_bias, pos, vel, rotor_cmd, mass, drag_linear, armed, min_height, alpha,
                 wind):
    """Disturbance estimate of the horizontal wind (N, 3) from onboard signals only, low-passed by alpha.

    The accelerometer measures thrust plus drag per unit mass (gravity is not a specific force), so
    drag = m R (f - b_a) - F z_body, and with SIH's drag -KDV (v - w) the wind is w = v + drag / KDV;
    F is the collective of the rotor commands (after the mixer's saturation). Below min_height (feet on
    the ground, whose push is not drag) the estimate is held; disarmed, it is reset.
    """
    for v in range(rot.shape[0]):
        if not armed[v]:
            for i in range(3):
                wind[v, i] = 0.0
            continue
        if pos[v, 2] <= min_height:
            continue
        collective = rotor_cmd[v, 0] + rotor_cmd[v, 1] + rotor_cmd[v, 2] + rotor_cmd[v, 3]
        for i in range(2):
            a = 0.0
            for j in range(3):
                a += rot[v, i, j] * (specific_force[v, j] - accel_bias[v, j])
            drag = mass * a - collective * rot[v, i, 2]
            raw = vel[v, i] + drag / drag_linear
            wind[v, i] += alpha * (raw - wind[v, i])
        # beyond what any drone here can fly in, an estimate is an artefact (a crash, a flip): bound it
        speed = np.sqrt(wind[v, 0] ** 2 + wind[v, 1] ** 2)
        if speed > WIND_ESTIMATE_MAX_M_S:
            wind[v, 0] *= WIND_ESTIMATE_MAX_M_S / speed
            wind[v, 1] *= WIND_ESTIMATE_MAX_M_S / speed


@numba.njit(cache=True)
def track(gain, mass, gravity, drag_linear, limits, pos, vel, euler, rates, p_ref, v_ref, a_ref, yaw_ref, armed,
          integral, saturated, dt, wind_ff, wrench):
    """Wrench [F, tau_x, tau_y, tau_z] (N, 4) that tracks the references; zero for disarmed vehicles.

    limits: TrackingLimits.as_array(). integral (N, 3): the velocity-error integral [m/s^2] (world),
    advanced by dt here and frozen while the tilt limit holds the vehicle back (anti-windup);
    saturated (N,) is set where the commanded tilt is at its limit; wind_ff (N, 3): the estimated wind,
    whose drag is fed forward (the integral takes what the estimate misses).
    """
    e = np.empty(12)
    tilt_max = limits[2]
    for v in range(pos.shape[0]):
        if not armed[v]:
            for i in range(4):
                wrench[v, i] = 0.0
                if i < 3:
                    integral[v, i] = 0.0
            saturated[v] = False
            continue
        yaw = euler[v, 2]
        c, s = math.cos(yaw), math.sin(yaw)
        # force the vehicle must produce along the plan (world), plus the integral, then in the heading frame
        fx = mass * (a_ref[v, 0] + integral[v, 0]) + drag_linear * (v_ref[v, 0] - wind_ff[v, 0])
        fy = mass * (a_ref[v, 1] + integral[v, 1]) + drag_linear * (v_ref[v, 1] - wind_ff[v, 1])
        fz = mass * (a_ref[v, 2] + gravity + integral[v, 2]) + drag_linear * (v_ref[v, 2] - wind_ff[v, 2])
        if fz < 0.1 * mass * gravity:
            fz = 0.1 * mass * gravity
        fh = math.sqrt(fx * fx + fy * fy)
        over = fh > fz * math.tan(tilt_max)
        if over:  # the reference alone asks for more than the tilt limit: keep the vertical force
            k = fz * math.tan(tilt_max) / fh
            fx *= k
            fy *= k
        fhx = c * fx + s * fy
        fhy = -s * fx + c * fy
        f_ff = math.sqrt(fx * fx + fy * fy + fz * fz)
        pitch_ref = math.atan2(fhx, fz)
        roll_ref = math.atan2(-fhy, math.sqrt(fhx * fhx + fz * fz))
        dx = p_ref[v, 0] - pos[v, 0]
        dy = p_ref[v, 1] - pos[v, 1]
        dvx = v_ref[v, 0] - vel[v, 0]
        dvy = v_ref[v, 1] - vel[v, 1]
        e[0] = c * dx + s * dy
        e[1] = -s * dx + c * dy
        e[2] = p_ref[v, 2] - pos[v, 2]
        e[3] = roll_ref - euler[v, 0]
        e[4] = pitch_ref - euler[v, 1]
        e[5] = (yaw_ref[v] - yaw + math.pi) % (2.0 * math.pi) - math.pi
        e[6] = c * dvx + s * dvy
        e[7] = -s * dvx + c * dvy
        e[8] = v_ref[v, 2] - vel[v, 2]
        e[9] = -rates[v, 0]
        e[10] = -rates[v, 1]
        e[11] = -rates[v, 2]
        _clip_norm2(e, 0, limits[0])
        e[2] = min(max(e[2], -limits[1]), limits[1])
        # The steady tilt the translational errors ask for is (k_p e_p + k_v e_v) / k_tilt; bound it
        # (and the vertical force they ask for) by scaling those errors together.
        d_roll = (gain[1, 0] * e[0] + gain[1, 1] * e[1] + gain[1, 6] * e[6] + gain[1, 7] * e[7]) / gain[1, 3]
        d_pitch = (gain[2, 0] * e[0] + gain[2, 1] * e[1] + gain[2, 6] * e[6] + gain[2, 7] * e[7]) / gain[2, 4]
        demand = math.sqrt(d_roll * d_roll + d_pitch * d_pitch)
        k = 1.0
        if demand > limits[3]:
            k = limits[3] / demand
        # the total, reference plus demand, stays inside the tilt limit (PX4 limitTilt)
        rr, pp = roll_ref + k * d_roll, pitch_ref + k * d_pitch
        if rr * rr + pp * pp > tilt_max * tilt_max and demand > 0.0:
            a = k * k * demand * demand
            b = 2.0 * k * (roll_ref * d_roll + pitch_ref * d_pitch)
            cc = roll_ref * roll_ref + pitch_ref * pitch_ref - tilt_max * tilt_max
            disc = b * b - 4.0 * a * cc
            scale = (-b + math.sqrt(disc)) / (2.0 * a) if disc > 0.0 else 0.0
            k *= min(max(scale, 0.0), 1.0)
            over = True
        saturated[v] = over
        if k < 1.0:
            e[0] *= k
            e[1] *= k
            e[6] *= k
            e[7] *= k
        # velocity-loop integral on PX4's velocity setpoint v_ref + K_p (p_ref - p) (so that no position
        # error remains at rest); the horizontal part is frozen while the tilt limit binds
        evx = v_ref[v, 0] + limits[8] * dx - vel[v, 0]
        evy = v_ref[v, 1] + limits[8] * dy - vel[v, 1]
        evz = v_ref[v, 2] + limits[9] * (p_ref[v, 2] - pos[v, 2]) - vel[v, 2]
        # (conditional integration: only near the reference, where the tracking errors are not clipped)
        if not over and dx * dx + dy * dy < limits[0] * limits[0]:
            integral[v, 0] += limits[5] * evx * dt
            integral[v, 1] += limits[5] * evy * dt
        if abs(p_ref[v, 2] - pos[v, 2]) < limits[1]:
            integral[v, 2] = min(max(integral[v, 2] + limits[6] * evz * dt, -limits[7]), limits[7])
        f_demand = abs(gain[0, 2] * e[2] + gain[0, 8] * e[8])
        if f_demand > limits[4]:
            e[2] *= limits[4] / f_demand
            e[8] *= limits[4] / f_demand
        for i in range(4):
            acc = 0.0
            for j in range(12):
                acc += gain[i, j] * e[j]
            wrench[v, i] = acc
        # the linear model's dF acts vertically: scale by the tilt so altitude holds in a bank
        tilt = math.cos(euler[v, 0]) * math.cos(euler[v, 1])
        wrench[v, 0] = f_ff + wrench[v, 0] / max(tilt, 0.5)

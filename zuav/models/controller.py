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
    tilt_ref_rad: float = math.radians(35.0)  # reference tilt from the planned acceleration
    tilt_demand_rad: float = math.radians(30.0)  # extra tilt the position/velocity errors may ask for
    vertical_force_n: float = 6.0  # collective thrust the altitude errors may add or remove

    def as_array(self) -> np.ndarray:
        return np.array([self.position_h_m, self.position_v_m, self.tilt_ref_rad, self.tilt_demand_rad,
                         self.vertical_force_n])


@numba.njit(cache=True)
def _clip_norm2(e, i, limit):
    n = math.sqrt(e[i] * e[i] + e[i + 1] * e[i + 1])
    if n > limit:
        e[i] *= limit / n
        e[i + 1] *= limit / n


@numba.njit(cache=True)
def track(gain, mass, gravity, drag_linear, limits, pos, vel, euler, rates, p_ref, v_ref, a_ref, yaw_ref, armed,
          wrench):
    """Wrench [F, tau_x, tau_y, tau_z] (N, 4) that tracks the references; zero for disarmed vehicles.

    limits: TrackingLimits.as_array().
    """
    e = np.empty(12)
    for v in range(pos.shape[0]):
        if not armed[v]:
            for i in range(4):
                wrench[v, i] = 0.0
            continue
        yaw = euler[v, 2]
        c, s = math.cos(yaw), math.sin(yaw)
        # force the vehicle must produce along the plan (world), then in the heading frame
        fx = mass * a_ref[v, 0] + drag_linear * v_ref[v, 0]
        fy = mass * a_ref[v, 1] + drag_linear * v_ref[v, 1]
        fz = mass * (a_ref[v, 2] + gravity) + drag_linear * v_ref[v, 2]
        if fz < 0.1 * mass * gravity:
            fz = 0.1 * mass * gravity
        fhx = c * fx + s * fy
        fhy = -s * fx + c * fy
        f_ff = math.sqrt(fx * fx + fy * fy + fz * fz)
        tmax = limits[2]
        pitch_ref = min(max(math.atan2(fhx, fz), -tmax), tmax)
        roll_ref = min(max(math.atan2(-fhy, math.sqrt(fhx * fhx + fz * fz)), -tmax), tmax)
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
        if demand > limits[3]:
            k = limits[3] / demand
            e[0] *= k
            e[1] *= k
            e[6] *= k
            e[7] *= k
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

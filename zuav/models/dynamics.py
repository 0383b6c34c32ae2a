"""Quadrotor rigid-body dynamics: the seed paper's 12-state model in ENU/FLU, with rotors.

State layout (the seed paper's order: position, Euler angles, linear velocity, angular velocity)::

    0..2   x, y, z          position, world ENU [m]
    3..5   roll, pitch, yaw Z-Y-X Euler angles [rad] (zuav.models.frames)
    6..8   vx, vy, vz       velocity, world ENU [m/s]
    9..11  p, q, r          body rates, FLU [rad/s]

Translational equations, from the seed (Sabatino, KTH 2015, eq. 2.22) written z-up::

    x'' = (F/m)(cos r cos y sin p + sin r sin y) - (kdv/m)(vx - wx)
    y'' = (F/m)(cos r sin y sin p - cos y sin r) - (kdv/m)(vy - wy)
    z'' = (F/m) cos r cos p - g                 - (kdv/m)(vz - wz)

Rotational equations are the seed's, with body rates in place of Euler rates (the two agree at hover;
Euler rates follow from the standard Z-Y-X kinematics) and PX4 SIH's angular damping::

    p' = ((Iyy - Izz) q r + tau_x - kdw p) / Ixx     (and cyclically)

Each of the four rotors has a first-order lag (PX4 SIH: u += dt/T_TAU (u_sp - u)) and thrust limits.
Integration is fixed-step RK4 over the 12 states plus the 4 rotor thrusts; ground contact is applied
after the step (flat ground at z = 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from zuav.models.frames import euler_to_rotation

GRAVITY = 9.80665  # standard gravity [m/s^2], ISO 80000-3

# state indices
POS = slice(0, 3)
EULER = slice(3, 6)
VEL = slice(6, 9)
RATES = slice(9, 12)
N_STATE = 12
N_ROTORS = 4


@dataclass(frozen=True)
class QuadrotorParams:
    """Physical parameters of the default vehicle. Every number cites where it comes from."""

    mass: float = 1.0  # kg, the seed (drone_simulator nonlinear_dynamics.py); equal to PX4 SIH_MASS
    ixx: float = 8.1e-3  # kg m^2, the seed (after "Different Linearization Control Techniques...", IEEE 6417914)
    iyy: float = 8.1e-3  # kg m^2, the seed
    izz: float = 14.2e-3  # kg m^2, the seed
    rotor_thrust_max: float = 5.0  # N per rotor, PX4 SIH_T_MAX
    rotor_torque_max: float = 0.1  # N m per rotor at full thrust, PX4 SIH_Q_MAX
    arm_x: float = 0.2  # m, rotor lever arm about the pitch axis, PX4 SIH_L_PITCH
    arm_y: float = 0.2  # m, rotor lever arm about the roll axis, PX4 SIH_L_ROLL
    motor_tau: float = 0.05  # s, first-order motor lag, PX4 SIH_T_TAU
    drag_linear: float = 1.0  # N/(m/s), PX4 SIH_KDV
    drag_angular: float = 0.025  # N m/(rad/s), PX4 SIH_KDW
    gravity: float = GRAVITY
    # Allocation and its inverse, filled in __post_init__.
    allocation: np.ndarray = field(init=False, repr=False, compare=False)
    allocation_inv: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        b = mixer_allocation(self.arm_x, self.arm_y, self.rotor_torque_max / self.rotor_thrust_max)
        object.__setattr__(self, "allocation", b)
        object.__setattr__(self, "allocation_inv", np.linalg.inv(b))

    @property
    def hover_thrust(self) -> float:
        """Collective thrust that balances gravity [N]."""
        return self.mass * self.gravity

    def as_array(self) -> np.ndarray:
        """Packed parameters for the compiled kernels (order fixed by the P_* indices below)."""
        return np.array(
            [
                self.mass, self.ixx, self.iyy, self.izz, self.rotor_thrust_max, self.motor_tau,
                self.drag_linear, self.drag_angular, self.gravity,
                *self.allocation.ravel(), *self.allocation_inv.ravel(),
            ]
        )


P_MASS, P_IXX, P_IYY, P_IZZ, P_TMAX, P_TAU, P_KDV, P_KDW, P_G = range(9)
P_ALLOC = 9  # 16 entries, row-major: wrench = B @ rotor_thrusts
P_ALLOC_INV = 25  # 16 entries


def mixer_allocation(arm_x: float, arm_y: float, torque_per_thrust: float) -> np.ndarray:
    """4x4 matrix B with [F, tau_x, tau_y, tau_z] (FLU) = B @ rotor thrusts.

    PX4's quad-X numbering (PX4 SIH sih.cpp, written there in FRD): rotor 0 front-right and 1 rear-left
    spin counter-clockwise seen from above, 2 front-left and 3 rear-right clockwise. A rotor at body
    (x, y) pushing T along +z makes a torque (y T, -x T); its drag torque opposes its spin, so a
    counter-clockwise rotor yaws the body clockwise (-z).
    """
    pos = np.array([[arm_x, -arm_y], [-arm_x, arm_y], [arm_x, arm_y], [-arm_x, -arm_y]])
    spin_ccw = np.array([True, True, False, False])
    b = np.empty((4, 4))
    for i in range(4):
        b[0, i] = 1.0
        b[1, i] = pos[i, 1]
        b[2, i] = -pos[i, 0]
        b[3, i] = -torque_per_thrust if spin_ccw[i] else torque_per_thrust
    return b


@numba.njit(cache=True)
def _derivative(s, m, tcmd, wind, p, ds, dm):
    """Time derivative of state s (12) and rotor thrusts m (4) for one vehicle."""
    sr, cr = math.sin(s[3]), math.cos(s[3])
    sp, cp = math.sin(s[4]), math.cos(s[4])
    sy, cy = math.sin(s[5]), math.cos(s[5])
    # wrench from rotor thrusts through the allocation matrix
    f = 0.0
    tx = 0.0
    ty = 0.0
    tz = 0.0
    for i in range(4):
        f += p[P_ALLOC + i] * m[i]
        tx += p[P_ALLOC + 4 + i] * m[i]
        ty += p[P_ALLOC + 8 + i] * m[i]
        tz += p[P_ALLOC + 12 + i] * m[i]
    mass = p[P_MASS]
    kdv = p[P_KDV] / mass
    a_thrust = f / mass
    ds[0] = s[6]
    ds[1] = s[7]
    ds[2] = s[8]
    # thrust along body z: the third column of R = Rz(yaw) Ry(pitch) Rx(roll) (zuav.models.frames)
    ds[6] = a_thrust * (cy * sp * cr + sy * sr) - kdv * (s[6] - wind[0])
    ds[7] = a_thrust * (sy * sp * cr - cy * sr) - kdv * (s[7] - wind[1])
    ds[8] = a_thrust * (cp * cr) - p[P_G] - kdv * (s[8] - wind[2])
    pr, qr, rr = s[9], s[10], s[11]
    ds[3] = pr + (qr * sr + rr * cr) * sp / cp
    ds[4] = qr * cr - rr * sr
    ds[5] = (qr * sr + rr * cr) / cp
    ixx, iyy, izz, kdw = p[P_IXX], p[P_IYY], p[P_IZZ], p[P_KDW]
    ds[9] = ((iyy - izz) * qr * rr + tx - kdw * pr) / ixx
    ds[10] = ((izz - ixx) * pr * rr + ty - kdw * qr) / iyy
    ds[11] = ((ixx - iyy) * pr * qr + tz - kdw * rr) / izz
    tau = p[P_TAU]
    for i in range(4):
        dm[i] = (tcmd[i] - m[i]) / tau


@numba.njit(cache=True)
def step_dynamics(state, motors, thrust_cmd, wind, params, dt, landed, specific_force, rotation, mean_rates):
    """Advance every vehicle by one RK4 step of ``dt`` seconds, in place.

    state (N, 12), motors (N, 4) rotor thrusts [N], thrust_cmd (N, 4) commanded rotor thrusts [N]
    (clipped here to [0, T_MAX]), wind (N, 3) ENU [m/s]. Writes landed (N,) bool and the specific
    force an accelerometer would feel over the step, body FLU [m/s^2], into specific_force (N, 3),
    the body-to-world rotation after the step into rotation (N, 3, 3), and the body rates averaged
    over the step (trapezoidal), what a delta-angle gyro reports, into mean_rates (N, 3).
    """
    n = state.shape[0]
    rot = np.empty((3, 3))
    k1 = np.empty(12)
    k2 = np.empty(12)
    k3 = np.empty(12)
    k4 = np.empty(12)
    m1 = np.empty(4)
    m2 = np.empty(4)
    m3 = np.empty(4)
    m4 = np.empty(4)
    st = np.empty(12)
    mt = np.empty(4)
    tcmd = np.empty(4)
    tmax = params[P_TMAX]
    for v in range(n):
        s = state[v]
        m = motors[v]
        w = wind[v]
        v_start0, v_start1, v_start2 = s[6], s[7], s[8]
        w_start0, w_start1, w_start2 = s[9], s[10], s[11]
        for i in range(4):
            c = thrust_cmd[v, i]
            tcmd[i] = 0.0 if c < 0.0 else (tmax if c > tmax else c)
        _derivative(s, m, tcmd, w, params, k1, m1)
        for i in range(12):
            st[i] = s[i] + 0.5 * dt * k1[i]
        for i in range(4):
            mt[i] = m[i] + 0.5 * dt * m1[i]
        _derivative(st, mt, tcmd, w, params, k2, m2)
        for i in range(12):
            st[i] = s[i] + 0.5 * dt * k2[i]
        for i in range(4):
            mt[i] = m[i] + 0.5 * dt * m2[i]
        _derivative(st, mt, tcmd, w, params, k3, m3)
        for i in range(12):
            st[i] = s[i] + dt * k3[i]
        for i in range(4):
            mt[i] = m[i] + dt * m3[i]
        _derivative(st, mt, tcmd, w, params, k4, m4)
        for i in range(12):
            s[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        for i in range(4):
            m[i] += dt / 6.0 * (m1[i] + 2.0 * m2[i] + 2.0 * m3[i] + m4[i])
        # body rates averaged over the step, taken before any ground contact changes them
        mr0 = 0.5 * (w_start0 + s[9])
        mr1 = 0.5 * (w_start1 + s[10])
        mr2 = 0.5 * (w_start2 + s[11])
        # yaw kept in [-pi, pi)
        s[5] = (s[5] + math.pi) % (2.0 * math.pi) - math.pi
        # collective thrust and its vertical component after the step
        f = 0.0
        for i in range(4):
            f += params[P_ALLOC + i] * m[i]
        euler_to_rotation(s[3], s[4], s[5], rot)
        mass = params[P_MASS]
        lifting = f * rot[2, 2] > mass * params[P_G]
        # Ground contact (flat ground at z = 0): the vehicle cannot sink; without enough thrust to
        # lift off it rests level on its legs, keeping only its heading.
        on_ground = False
        snap_roll = 0.0
        snap_pitch = 0.0
        if s[2] <= 0.0:
            s[2] = 0.0
            if s[8] < 0.0:
                s[8] = 0.0
            if not lifting:
                on_ground = True
                snap_roll = -s[3]
                snap_pitch = -s[4]
                s[3] = 0.0
                s[4] = 0.0
                for i in range(6, 12):
                    s[i] = 0.0
                euler_to_rotation(s[3], s[4], s[5], rot)
        landed[v] = on_ground
        # Specific force in body axes: the step's mean acceleration plus gravity, as a delta-velocity
        # IMU reports it. This includes thrust and drag in flight and the ground's push and contact
        # impulses on the ground, so integrating the accelerometer reproduces the velocity change.
        g = params[P_G]
        a0 = (s[6] - v_start0) / dt
        a1 = (s[7] - v_start1) / dt
        a2 = (s[8] - v_start2) / dt + g
        for i in range(3):
            specific_force[v, i] = rot[0, i] * a0 + rot[1, i] * a1 + rot[2, i] * a2
            for j in range(3):
                rotation[v, i, j] = rot[i, j]
        # levelling on the legs is a rotation the gyro sees too (small-angle, body ~ world axes)
        mean_rates[v, 0] = mr0 + snap_roll / dt
        mean_rates[v, 1] = mr1 + snap_pitch / dt
        mean_rates[v, 2] = mr2


@numba.njit(cache=True)
def mix(wrench, params, thrust_cmd):
    """Rotor thrusts for a desired wrench [F, tau_x, tau_y, tau_z] (N, 4), saturated to [0, T_MAX].

    Desaturation keeps collective thrust and roll/pitch authority first: when a rotor would leave its
    range, yaw torque is scaled down before the rotors are clipped (as PX4's mixer gives up yaw first).
    """
    tmax = params[P_TMAX]
    n = wrench.shape[0]
    for v in range(n):
        base = np.zeros(4)
        yaw = np.zeros(4)
        for i in range(4):
            for j in range(3):
                base[i] += params[P_ALLOC_INV + 4 * i + j] * wrench[v, j]
            yaw[i] = params[P_ALLOC_INV + 4 * i + 3] * wrench[v, 3]
        scale = 1.0
        for i in range(4):
            t = base[i] + yaw[i]
            if t > tmax and yaw[i] > 0.0:
                scale = min(scale, max(0.0, (tmax - base[i]) / yaw[i]))
            elif t < 0.0 and yaw[i] < 0.0:
                scale = min(scale, max(0.0, -base[i] / yaw[i]))
        for i in range(4):
            t = base[i] + scale * yaw[i]
            thrust_cmd[v, i] = 0.0 if t < 0.0 else (tmax if t > tmax else t)


def hover_state(n: int, position: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """States (N, 12) at rest and rotor thrusts (N, 4) at the hover equilibrium of the default vehicle."""
    p = QuadrotorParams()
    state = np.zeros((n, N_STATE))
    if position is not None:
        state[:, POS] = position
    motors = np.full((n, N_ROTORS), p.hover_thrust / 4.0)
    return state, motors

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
Integration is fixed-step RK4 over the 12 states plus the 4 rotor thrusts; ground contact (the feet as
spring-dampers with friction) is part of the derivative, on the plane z = 0 or a terrain
(zuav.models.scene.terrain_at: along its normal under each foot).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from zuav.models.frames import rotation_to_euler
from zuav.models.scene import FLAT_GRID, FLAT_HDR, terrain_at

# [D] how far above the terrain under its centre a vehicle's feet may touch: a foot 0.3 m off the centre
# over a slope of up to 70 degrees (tan 70 = 2.7, 0.8 m higher)
TERRAIN_REACH_MARGIN_M = 1.0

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
    # Angular damping: PX4 SIH pairs SIH_KDW = 0.025 N m s with SIH_IXX = SIH_IYY = 0.025 kg m^2, a rate
    # time constant I/KDW of 1 s; kept here for the seed's inertia: kdw = I / (1 s) per axis.
    rate_time_constant_s: float = 0.025 / 0.025  # s, PX4 SIH_IXX / SIH_KDW
    gravity: float = GRAVITY
    # Ground contact: four feet under the body, each a penalty spring-damper with friction, stable under
    # RK4 at 250 Hz (../shared/reference/wind-contact-ekf.md §2.4: omega_n dt = 0.4 vertically, 0.45 in
    # roll/pitch; c dt / m and c dt / I well below 2.78). [D]
    foot_xy: float = 0.1  # m, feet at (+-0.1, +-0.1) in the body x-y plane [D]
    foot_stiffness: float = 2500.0  # N/m per foot: omega_n = sqrt(4 k / m) = 100 rad/s, static sag 1 mm [D]
    foot_damping: float = 25.0  # N s/m per foot: vertical damping ratio 0.5 [D]
    foot_damping_ramp_m: float = 0.5e-3  # damping grows over this depth: no force step at touchdown (Hunt-Crossley-like)
    ground_friction: float = 1.0  # Coulomb coefficient, the SDF surface default mu = 1 (sdformat surface.sdf)
    friction_slip_m_s: float = 0.05  # tanh regularisation: mu F_n dt / (m v_eps) = 0.8 < 2 (ibid. §2.4) [D]
    # Allocation and its inverse, filled in __post_init__.
    allocation: np.ndarray = field(init=False, repr=False, compare=False)
    allocation_inv: np.ndarray = field(init=False, repr=False, compare=False)

    @property
    def drag_angular(self) -> np.ndarray:
        """Per-axis angular damping [N m s/rad], I / rate_time_constant_s."""
        return np.array([self.ixx, self.iyy, self.izz]) / self.rate_time_constant_s

    @property
    def static_sag_m(self) -> float:
        """How far the feet sink under the vehicle's weight at rest."""
        return self.mass * self.gravity / (4.0 * self.foot_stiffness)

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
        f = self.foot_xy
        return np.array(
            [
                self.mass, self.ixx, self.iyy, self.izz, self.rotor_thrust_max, self.motor_tau,
                self.drag_linear, self.gravity,
                *self.allocation.ravel(), *self.allocation_inv.ravel(), *self.drag_angular,
                2.0 * f, self.foot_stiffness, self.foot_damping, self.foot_damping_ramp_m, self.ground_friction,
                self.friction_slip_m_s, f, -f, -f, f, f, f, -f, -f,
            ]
        )


P_MASS, P_IXX, P_IYY, P_IZZ, P_TMAX, P_TAU, P_KDV, P_G = range(8)
P_ALLOC = 8  # 16 entries, row-major: wrench = B @ rotor_thrusts
P_ALLOC_INV = 24  # 16 entries
P_KDW = 40  # 3 entries, per axis
P_FOOT_REACH, P_K_FOOT, P_C_FOOT, P_RAMP, P_MU, P_V_EPS = range(43, 49)  # contact is checked below P_FOOT_REACH
P_FEET = 49  # 4 feet x (x, y) in body axes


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
def quat_to_rotation(q, out):
    """Body-to-world rotation matrix of a unit quaternion q = [w, x, y, z]."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    out[0, 0] = 1.0 - 2.0 * (y * y + z * z)
    out[0, 1] = 2.0 * (x * y - w * z)
    out[0, 2] = 2.0 * (x * z + w * y)
    out[1, 0] = 2.0 * (x * y + w * z)
    out[1, 1] = 1.0 - 2.0 * (x * x + z * z)
    out[1, 2] = 2.0 * (y * z - w * x)
    out[2, 0] = 2.0 * (x * z - w * y)
    out[2, 1] = 2.0 * (y * z + w * x)
    out[2, 2] = 1.0 - 2.0 * (x * x + y * y)


@numba.njit(cache=True)
def euler_to_quat(roll, pitch, yaw, q):
    """q = q_z(yaw) q_y(pitch) q_x(roll), the quaternion of R = Rz Ry Rx."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    q[0] = cy * cp * cr + sy * sp * sr
    q[1] = cy * cp * sr - sy * sp * cr
    q[2] = cy * sp * cr + sy * cp * sr
    q[3] = sy * cp * cr - cy * sp * sr


@numba.njit(cache=True, inline="always")
def _airframe(x, m, wind, p, rot):
    """Thrust, drag and gravity (world axes, N) and the rotors' torque (body axes, N m) of one vehicle;
    writes its rotation into rot."""
    quat_to_rotation(x[3:7], rot)
    f = 0.0
    tx = 0.0
    ty = 0.0
    tz = 0.0
    for i in range(4):
        f += p[P_ALLOC + i] * m[i]
        tx += p[P_ALLOC + 4 + i] * m[i]
        ty += p[P_ALLOC + 8 + i] * m[i]
        tz += p[P_ALLOC + 12 + i] * m[i]
    kdv = p[P_KDV]
    # aerodynamic drag on airspeed (PX4 SIH: F = -SIH_KDV v_apparent)
    fx = f * rot[0, 2] - kdv * (x[7] - wind[0])
    fy = f * rot[1, 2] - kdv * (x[8] - wind[1])
    fz = f * rot[2, 2] - kdv * (x[9] - wind[2]) - p[P_MASS] * p[P_G]
    return fx, fy, fz, tx, ty, tz


@numba.njit(cache=True, inline="always")
def _world_rates(x, rot):
    """The body rates in world axes."""
    pr, qr, rr = x[10], x[11], x[12]
    return (rot[0, 0] * pr + rot[0, 1] * qr + rot[0, 2] * rr, rot[1, 0] * pr + rot[1, 1] * qr + rot[1, 2] * rr,
            rot[2, 0] * pr + rot[2, 1] * qr + rot[2, 2] * rr)


@numba.njit(cache=True, inline="always")
def _rates_of(x, m, tcmd, p, dx, dm, fx, fy, fz, tx, ty, tz):
    """dx, dm from the total force (world) and torque (body) on one vehicle."""
    qw, qx, qy, qz = x[3], x[4], x[5], x[6]
    pr, qr, rr = x[10], x[11], x[12]
    mass = p[P_MASS]
    dx[0] = x[7]
    dx[1] = x[8]
    dx[2] = x[9]
    dx[7] = fx / mass
    dx[8] = fy / mass
    dx[9] = fz / mass
    # quaternion kinematics q' = q (x) [0, w] / 2: valid through any orientation
    dx[3] = 0.5 * (-qx * pr - qy * qr - qz * rr)
    dx[4] = 0.5 * (qw * pr + qy * rr - qz * qr)
    dx[5] = 0.5 * (qw * qr + qz * pr - qx * rr)
    dx[6] = 0.5 * (qw * rr + qx * qr - qy * pr)
    ixx, iyy, izz = p[P_IXX], p[P_IYY], p[P_IZZ]
    dx[10] = ((iyy - izz) * qr * rr + tx - p[P_KDW] * pr) / ixx
    dx[11] = ((izz - ixx) * pr * rr + ty - p[P_KDW + 1] * qr) / iyy
    dx[12] = ((ixx - iyy) * pr * qr + tz - p[P_KDW + 2] * rr) / izz
    tau = p[P_TAU]
    for i in range(4):
        dm[i] = (tcmd[i] - m[i]) / tau


@numba.njit(cache=True)
def _derivative(x, m, tcmd, wind, p, dx, dm, rot):
    """Time derivative of the integration state x (13: position, quaternion [w x y z], velocity,
    body rates) and rotor thrusts m (4) for one vehicle, with ground contact at the feet on the plane
    z = 0 (_derivative_terrain: on a terrain; the same terms with the normal (0, 0, 1)). rot (3, 3) is
    scratch space."""
    fx, fy, fz, tx, ty, tz = _airframe(x, m, wind, p, rot)
    # ground contact: a spring-damper with friction at each foot (flat ground z = 0); no impulses
    z = x[2]
    if z < p[P_FOOT_REACH]:
        wx, wy, wz = _world_rates(x, rot)
        k, c, ramp, mu, v_eps = p[P_K_FOOT], p[P_C_FOOT], p[P_RAMP], p[P_MU], p[P_V_EPS]
        twx = 0.0
        twy = 0.0
        twz = 0.0
        for i in range(4):
            bx = p[P_FEET + 2 * i]
            by = p[P_FEET + 2 * i + 1]
            rx = rot[0, 0] * bx + rot[0, 1] * by  # foot relative to the centre of mass, world axes
            ry = rot[1, 0] * bx + rot[1, 1] * by
            rz = rot[2, 0] * bx + rot[2, 1] * by
            depth = -(z + rz)
            if depth <= 0.0:
                continue
            vfx = x[7] + wy * rz - wz * ry  # foot velocity v + w x r
            vfy = x[8] + wz * rx - wx * rz
            vfz = x[9] + wx * ry - wy * rx
            damp = c * (depth / ramp if depth < ramp else 1.0)
            fn = k * depth - damp * vfz
            if fn <= 0.0:
                continue
            vt = math.sqrt(vfx * vfx + vfy * vfy)
            ft = 0.0
            if vt > 1e-9:
                ft = mu * fn * math.tanh(vt / v_eps) / vt
            cfx = -ft * vfx
            cfy = -ft * vfy
            fx += cfx
            fy += cfy
            fz += fn
            twx += ry * fn - rz * cfy
            twy += rz * cfx - rx * fn
            twz += rx * cfy - ry * cfx
        tx += rot[0, 0] * twx + rot[1, 0] * twy + rot[2, 0] * twz  # into body axes
        ty += rot[0, 1] * twx + rot[1, 1] * twy + rot[2, 1] * twz
        tz += rot[0, 2] * twx + rot[1, 2] * twy + rot[2, 2] * twz
    _rates_of(x, m, tcmd, p, dx, dm, fx, fy, fz, tx, ty, tz)


@numba.njit(cache=True)
def _derivative_terrain(x, m, tcmd, wind, p, dx, dm, rot, tgrid, thdr):
    """_derivative with the feet on the terrain (tgrid, thdr: zuav.models.scene.terrain_at): each foot's
    contact along the ground's normal under it, friction in its tangent plane. rot (3, 3) is scratch."""
    fx, fy, fz, tx, ty, tz = _airframe(x, m, wind, p, rot)
    # the reach test allows for a foot over higher ground on a slope (TERRAIN_REACH_MARGIN_M)
    z = x[2]
    hc = terrain_at(tgrid, thdr, x[0], x[1])[0]
    if z - hc < p[P_FOOT_REACH] + TERRAIN_REACH_MARGIN_M:
        wx, wy, wz = _world_rates(x, rot)
        k, c, ramp, mu, v_eps = p[P_K_FOOT], p[P_C_FOOT], p[P_RAMP], p[P_MU], p[P_V_EPS]
        twx = 0.0
        twy = 0.0
        twz = 0.0
        for i in range(4):
            bx = p[P_FEET + 2 * i]
            by = p[P_FEET + 2 * i + 1]
            rx = rot[0, 0] * bx + rot[0, 1] * by  # foot relative to the centre of mass, world axes
            ry = rot[1, 0] * bx + rot[1, 1] * by
            rz = rot[2, 0] * bx + rot[2, 1] * by
            h, gx, gy = terrain_at(tgrid, thdr, x[0] + rx, x[1] + ry)
            norm = math.sqrt(gx * gx + gy * gy + 1.0)
            nx, ny, nz = -gx / norm, -gy / norm, 1.0 / norm
            depth = (h - (z + rz)) * nz  # into the ground, along its normal (the tangent plane's distance)
            if depth <= 0.0:
                continue
            vfx = x[7] + wy * rz - wz * ry  # foot velocity v + w x r
            vfy = x[8] + wz * rx - wx * rz
            vfz = x[9] + wx * ry - wy * rx
            vn = vfx * nx + vfy * ny + vfz * nz
            damp = c * (depth / ramp if depth < ramp else 1.0)
            fn = k * depth - damp * vn
            if fn <= 0.0:
                continue
            vtx, vty, vtz = vfx - vn * nx, vfy - vn * ny, vfz - vn * nz  # sliding, in the tangent plane
            vt = math.sqrt(vtx * vtx + vty * vty + vtz * vtz)
            ft = 0.0
            if vt > 1e-9:
                ft = mu * fn * math.tanh(vt / v_eps) / vt
            cfx = fn * nx - ft * vtx
            cfy = fn * ny - ft * vty
            cfz = fn * nz - ft * vtz
            fx += cfx
            fy += cfy
            fz += cfz
            twx += ry * cfz - rz * cfy
            twy += rz * cfx - rx * cfz
            twz += rx * cfy - ry * cfx
        tx += rot[0, 0] * twx + rot[1, 0] * twy + rot[2, 0] * twz  # into body axes
        ty += rot[0, 1] * twx + rot[1, 1] * twy + rot[2, 1] * twz
        tz += rot[0, 2] * twx + rot[1, 2] * twy + rot[2, 2] * twz
    _rates_of(x, m, tcmd, p, dx, dm, fx, fy, fz, tx, ty, tz)


def step_dynamics(state, motors, thrust_cmd, wind, params, dt, landed, specific_force, rotation, mean_rates,
                  tgrid=FLAT_GRID, thdr=FLAT_HDR):
    """One RK4 step of every vehicle over the terrain (the plane z = 0 by default): _step_dynamics."""
    _step_dynamics(state, motors, thrust_cmd, wind, params, dt, landed, specific_force, rotation, mean_rates,
                   tgrid, thdr)


@numba.njit(cache=True)
def _step_dynamics(state, motors, thrust_cmd, wind, params, dt, landed, specific_force, rotation, mean_rates,
                   tgrid, thdr):
    """Advance every vehicle by one RK4 step of ``dt`` seconds, in place.

    state (N, 12), motors (N, 4) rotor thrusts [N], thrust_cmd (N, 4) commanded rotor thrusts [N]
    (clipped here to [0, T_MAX]), wind (N, 3) ENU [m/s]. The attitude is integrated as a quaternion
    and written back as Z-Y-X Euler angles. Writes landed (N,) bool (resting on the ground), the
    specific force an accelerometer feels over the step, body FLU [m/s^2], into specific_force (N, 3),
    the body-to-world rotation after the step into rotation (N, 3, 3), and the body rates averaged
    over the step (trapezoidal), what a delta-angle gyro reports, into mean_rates (N, 3).
    """
    n = state.shape[0]
    nx = 13
    rot = np.empty((3, 3))
    x = np.empty(nx)
    k1 = np.empty(nx)
    k2 = np.empty(nx)
    k3 = np.empty(nx)
    k4 = np.empty(nx)
    m1 = np.empty(4)
    m2 = np.empty(4)
    m3 = np.empty(4)
    m4 = np.empty(4)
    xt = np.empty(nx)
    mt = np.empty(4)
    tcmd = np.empty(4)
    tmax = params[P_TMAX]
    g = params[P_G]
    flat = tgrid.shape[0] == 1 and tgrid.shape[1] == 1  # the plane z = 0: the flat derivative
    for v in range(n):
        s = state[v]
        m = motors[v]
        w = wind[v]
        for i in range(3):
            x[i] = s[i]
            x[7 + i] = s[6 + i]
            x[10 + i] = s[9 + i]
        euler_to_quat(s[3], s[4], s[5], x[3:7])
        for i in range(4):
            c = thrust_cmd[v, i]
            tcmd[i] = 0.0 if c < 0.0 else (tmax if c > tmax else c)
        if flat:
            _derivative(x, m, tcmd, w, params, k1, m1, rot)
        else:
            _derivative_terrain(x, m, tcmd, w, params, k1, m1, rot, tgrid, thdr)
        for i in range(nx):
            xt[i] = x[i] + 0.5 * dt * k1[i]
        for i in range(4):
            mt[i] = m[i] + 0.5 * dt * m1[i]
        if flat:
            _derivative(xt, mt, tcmd, w, params, k2, m2, rot)
        else:
            _derivative_terrain(xt, mt, tcmd, w, params, k2, m2, rot, tgrid, thdr)
        for i in range(nx):
            xt[i] = x[i] + 0.5 * dt * k2[i]
        for i in range(4):
            mt[i] = m[i] + 0.5 * dt * m2[i]
        if flat:
            _derivative(xt, mt, tcmd, w, params, k3, m3, rot)
        else:
            _derivative_terrain(xt, mt, tcmd, w, params, k3, m3, rot, tgrid, thdr)
        for i in range(nx):
            xt[i] = x[i] + dt * k3[i]
        for i in range(4):
            mt[i] = m[i] + dt * m3[i]
        if flat:
            _derivative(xt, mt, tcmd, w, params, k4, m4, rot)
        else:
            _derivative_terrain(xt, mt, tcmd, w, params, k4, m4, rot, tgrid, thdr)
        for i in range(nx):
            x[i] += dt / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        for i in range(4):
            m[i] += dt / 6.0 * (m1[i] + 2.0 * m2[i] + 2.0 * m3[i] + m4[i])
        qn = math.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5] + x[6] * x[6])
        for i in range(3, 7):
            x[i] /= qn
        quat_to_rotation(x[3:7], rot)
        roll, pitch, yaw = rotation_to_euler(rot)
        a0 = (x[7] - s[6]) / dt
        a1 = (x[8] - s[7]) / dt
        a2 = (x[9] - s[8]) / dt + g
        for i in range(3):
            mean_rates[v, i] = 0.5 * (s[9 + i] + x[10 + i])
            s[i] = x[i]
            s[6 + i] = x[7 + i]
            s[9 + i] = x[10 + i]
        s[3] = roll
        s[4] = pitch
        s[5] = yaw
        # Specific force in body axes: the step's mean acceleration plus gravity, as a delta-velocity
        # IMU reports it (thrust, drag and the ground's push alike).
        for i in range(3):
            specific_force[v, i] = rot[0, i] * a0 + rot[1, i] * a1 + rot[2, i] * a2
            for j in range(3):
                rotation[v, i, j] = rot[i, j]
        # on its feet on the ground (in wind stronger than mu m g / KDV ~ 10 m/s it may slide along)
        if flat:
            landed[v] = s[2] - tgrid[0, 0] < 0.01 and abs(x[9]) < 0.1 and rot[2, 2] > 0.9
        else:  # on a slope: its feet on the ground, its z axis within 26 degrees of the ground's normal
            h, gx, gy = terrain_at(tgrid, thdr, s[0], s[1])
            norm = math.sqrt(1.0 + gx * gx + gy * gy)
            up = (-gx * rot[0, 2] - gy * rot[1, 2] + rot[2, 2]) / norm
            landed[v] = (s[2] - h) / norm < 0.01 and abs(x[9]) < 0.1 and up > 0.9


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

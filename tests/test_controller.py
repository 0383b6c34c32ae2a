"""LQR: closed-loop stability of the hover linearisation (also with the motor lag) and tracking."""

import math

import numpy as np
import pytest

from zuav.models.controller import TrackingLimits, hover_linearisation, lqr_gain, track

LIMITS = TrackingLimits().as_array()
from zuav.models.dynamics import QuadrotorParams, hover_state, mix, step_dynamics
from zuav.models.planner import generate

P = QuadrotorParams()


def test_lqr_closed_loop_eigenvalues_are_stable():
    k = lqr_gain(P)
    a, b = hover_linearisation(P)
    assert np.linalg.eigvals(a).real.max() >= 0  # the open loop is not stable
    assert np.linalg.eigvals(a - b @ k).real.max() < -0.5


def test_lqr_stays_stable_with_the_unmodelled_motor_lag():
    k = lqr_gain(P)
    a, b = hover_linearisation(P)
    tau = P.motor_tau
    aug = np.zeros((16, 16))
    aug[:12, :12] = a
    aug[:12, 12:] = b  # the wrench is a lagged copy of the command -K x
    aug[12:, :12] = -k / tau
    aug[12:, 12:] = -np.eye(4) / tau
    assert np.linalg.eigvals(aug).real.max() < -0.5


def test_lqr_tracks_a_primitive_with_feed_forward_on_true_state():
    pa = P.as_array()
    gain = lqr_gain(P)
    s, m = hover_state(1, [0.0, 0.0, 10.0])
    prim = generate([0, 0, 10], 0, 0, [20, 10, 15], 0, 0, 8.0)
    wrench, cmd = np.zeros((1, 4)), np.zeros((1, 4))
    landed, sf, rot = np.zeros(1, bool), np.zeros((1, 3)), np.zeros((1, 3, 3))
    worst = 0.0
    dt = 0.004
    integral, saturated = np.zeros((1, 3)), np.zeros(1, bool)
    for k in range(2500):
        t = min(k * dt, 8.0)
        pr, vr, ar = prim.position(t), prim.velocity(t), prim.acceleration(t)
        worst = max(worst, float(np.linalg.norm(s[0, :3] - pr[0])))
        track(gain, P.mass, P.gravity, P.drag_linear, LIMITS, s[:, 0:3], s[:, 6:9], s[:, 3:6], s[:, 9:12], pr, vr, ar,
              np.zeros(1), np.ones(1, bool), integral, saturated, dt, np.zeros((1, 3)), wrench)
        mix(wrench, pa, cmd)
        step_dynamics(s, m, cmd, np.zeros((1, 3)), pa, dt, landed, sf, rot, np.zeros((1, 3)))
    assert worst < 0.1
    assert np.linalg.norm(s[0, :3] - [20, 10, 15]) < 0.01


def test_disarmed_vehicle_gets_no_thrust():
    wrench = np.ones((2, 4))
    z = np.zeros((2, 3))
    track(lqr_gain(P), P.mass, P.gravity, P.drag_linear, LIMITS, z, z, z, z, z, z, z, np.zeros(2),
          np.array([False, True]), np.ones((2, 3)), np.zeros(2, bool), 0.004, np.zeros((2, 3)), wrench)
    assert np.all(wrench[0] == 0) and wrench[1, 0] > 0


def test_a_far_reference_is_approached_at_bounded_speed_without_losing_altitude():
    pa = P.as_array()
    gain = lqr_gain(P)
    s, m = hover_state(1, [0.0, 0.0, 10.0])
    goal = np.array([[60.0, 0.0, 10.0]])
    wrench, cmd = np.zeros((1, 4)), np.zeros((1, 4))
    landed, sf, rot = np.zeros(1, bool), np.zeros((1, 3)), np.zeros((1, 3, 3))
    lowest, fastest = 10.0, 0.0
    z3 = np.zeros((1, 3))
    integral, saturated = np.zeros((1, 3)), np.zeros(1, bool)
    for _ in range(int(25 / 0.004)):
        track(gain, P.mass, P.gravity, P.drag_linear, LIMITS, s[:, 0:3], s[:, 6:9], s[:, 3:6], s[:, 9:12], goal,
              z3, z3, np.zeros(1), np.ones(1, bool), integral, saturated, 0.004, np.zeros((1, 3)), wrench)
        mix(wrench, pa, cmd)
        step_dynamics(s, m, cmd, z3, pa, 0.004, landed, sf, rot, np.zeros((1, 3)))
        lowest = min(lowest, s[0, 2])
        fastest = max(fastest, float(np.linalg.norm(s[0, 6:8])))
    assert lowest > 9.0 and fastest < 8.0
    assert np.linalg.norm(s[0, :3] - goal[0]) < 0.2


def test_the_integral_holds_station_in_steady_wind_and_tilt_stays_within_px4_limit():
    """MPC_XY_VEL_I_ACC removes the steady offset that 7 m/s of drag would leave; MPC_TILTMAX_AIR caps tilt."""
    pa = P.as_array()
    gain = lqr_gain(P)
    s, m = hover_state(1, [0.0, 0.0, 10.0])
    goal = np.array([[0.0, 0.0, 10.0]])
    wind = np.array([[7.0, 0.0, 0.0]])
    wrench, cmd = np.zeros((1, 4)), np.zeros((1, 4))
    landed, sf, rot = np.zeros(1, bool), np.zeros((1, 3)), np.zeros((1, 3, 3))
    integral, saturated = np.zeros((1, 3)), np.zeros(1, bool)
    z3 = np.zeros((1, 3))
    worst_tilt = 0.0
    for _ in range(int(60 / 0.004)):
        track(gain, P.mass, P.gravity, P.drag_linear, LIMITS, s[:, 0:3], s[:, 6:9], s[:, 3:6], s[:, 9:12], goal,
              z3, z3, np.zeros(1), np.ones(1, bool), integral, saturated, 0.004, np.zeros((1, 3)), wrench)
        mix(wrench, pa, cmd)
        step_dynamics(s, m, cmd, wind, pa, 0.004, landed, sf, rot, np.zeros((1, 3)))
        worst_tilt = max(worst_tilt, math.degrees(math.acos(min(1.0, rot[0, 2, 2]))))
    assert np.linalg.norm(s[0, :3] - goal[0]) < 0.1
    assert math.degrees(math.atan(7.0 / 9.80665)) == pytest.approx(
        math.degrees(math.acos(rot[0, 2, 2])), abs=1.5)  # the equilibrium tilt atan(D / m g)
    assert worst_tilt < 47.0

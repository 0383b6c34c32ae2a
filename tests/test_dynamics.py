"""Dynamics: equilibrium, free fall, torque signs in ENU/FLU, motor lag, ground contact, vectorisation."""

import math

import numpy as np
import pytest

from zuav.models.dynamics import QuadrotorParams, hover_state, mix, step_dynamics

P = QuadrotorParams()
PA = P.as_array()
DT = 0.004


def run(state, motors, cmd, seconds, wind=None):
    n = state.shape[0]
    wind = np.zeros((n, 3)) if wind is None else wind
    landed = np.zeros(n, bool)
    sf = np.zeros((n, 3))
    rot = np.zeros((n, 3, 3))
    for _ in range(int(round(seconds / DT))):
        step_dynamics(state, motors, cmd, wind, PA, DT, landed, sf, rot, np.zeros((n, 3)))
    return landed, sf, rot


def test_mixer_allocation_inverts_and_hover_thrust_balances_gravity():
    thrusts = np.full(4, P.hover_thrust / 4)
    wrench = P.allocation @ thrusts
    assert wrench[0] == pytest.approx(P.mass * P.gravity)
    assert np.allclose(wrench[1:], 0.0)
    assert np.allclose(P.allocation @ P.allocation_inv, np.eye(4))


def test_hover_equilibrium_holds_for_ten_seconds():
    s, m = hover_state(1, [0.0, 0.0, 10.0])
    cmd = m.copy()
    landed, sf, _ = run(s, m, cmd, 10.0)
    assert np.abs(s[0, [0, 1, 3, 4, 5, 6, 7, 8, 9, 10, 11]]).max() < 1e-12
    assert s[0, 2] == pytest.approx(10.0, abs=1e-9)
    assert not landed[0]
    assert sf[0] == pytest.approx([0.0, 0.0, P.gravity], abs=1e-9)


def test_free_fall_with_linear_drag_matches_the_closed_form():
    s, m = hover_state(1, [0.0, 0.0, 100.0])
    m[:] = 0.0
    cmd = np.zeros((1, 4))
    t = 2.0
    run(s, m, cmd, t)
    k = P.drag_linear / P.mass
    v = -P.gravity / k * (1 - math.exp(-k * t))
    z = 100.0 - P.gravity / k * (t - (1 - math.exp(-k * t)) / k)
    assert s[0, 8] == pytest.approx(v, abs=1e-8)
    assert s[0, 2] == pytest.approx(z, abs=1e-8)


def _torque_response(rotor_delta):
    s, m = hover_state(1, [0.0, 0.0, 50.0])
    m[0] += rotor_delta
    cmd = m.copy()
    run(s, m, cmd, DT)
    return s[0]


def test_left_rotors_up_rolls_left_side_up_and_accelerates_right():
    # rotors 1 (rear-left) and 2 (front-left) push harder: positive roll about x (FLU)
    s = _torque_response(np.array([0.0, 0.1, 0.1, 0.0]))
    tau = 0.2 * 0.2
    assert s[9] == pytest.approx(tau / P.ixx * DT, rel=0.05)
    assert s[9] > 0 and abs(s[10]) < 1e-12 and abs(s[11]) < 1e-12
    s, m = hover_state(1, [0.0, 0.0, 50.0])
    s[0, 3] = 0.1  # rolled right side down ... positive roll lifts the left side: thrust tilts to -y
    run(s, m, m.copy(), 0.2)
    assert s[0, 7] < 0


def test_rear_rotors_up_pitches_nose_down_and_accelerates_forward():
    s = _torque_response(np.array([0.0, 0.1, 0.0, 0.1]))
    assert s[10] > 0 and abs(s[9]) < 1e-12
    s, m = hover_state(1, [0.0, 0.0, 50.0])
    s[0, 4] = 0.1
    run(s, m, m.copy(), 0.2)
    assert s[0, 6] > 0  # positive pitch accelerates along +x (east at yaw 0)


def test_clockwise_rotors_up_yaws_counter_clockwise():
    s = _torque_response(np.array([0.0, 0.0, 0.1, 0.1]))
    assert s[11] > 0
    assert s[11] == pytest.approx(2 * 0.1 * 0.02 / P.izz * DT, rel=0.05)


def test_motor_lag_reaches_63_percent_after_one_time_constant():
    s, m = hover_state(1, [0.0, 0.0, 50.0])
    m[:] = 1.0
    cmd = np.full((1, 4), 2.0)
    run(s, m, cmd, 0.048)  # 12 steps
    assert m[0, 0] == pytest.approx(1.0 + (1 - math.exp(-0.048 / P.motor_tau)), abs=1e-6)


def test_rotor_commands_are_clipped_to_thrust_limits():
    s, m = hover_state(1, [0.0, 0.0, 50.0])
    cmd = np.full((1, 4), 100.0)
    run(s, m, cmd, 1.0)
    assert m.max() <= P.rotor_thrust_max + 1e-9


def test_vehicle_on_ground_rests_at_its_static_sag_and_lifts_off_with_thrust():
    s, m = hover_state(1, [0.0, 0.0, 0.0])
    m[:] = 0.0
    landed, sf, _ = run(s, m, np.zeros((1, 4)), 1.0)
    assert landed[0] and s[0, 2] == pytest.approx(-P.static_sag_m, abs=1e-5) and abs(s[0, 8]) < 1e-4
    assert sf[0] == pytest.approx([0.0, 0.0, P.gravity], abs=1e-3)
    s2, m2 = hover_state(1, [0.0, 0.0, 0.5])
    m2[:] = 0.0
    landed, sf, _ = run(s2, m2, np.zeros((1, 4)), 2.0)
    assert landed[0] and s2[0, 2] == pytest.approx(-P.static_sag_m, abs=1e-4)
    landed, _, _ = run(s, m, np.full((1, 4), 4.0), 1.0)
    assert not landed[0] and s[0, 2] > 0.5


def test_touchdown_is_smooth_enough_for_the_imu_and_levels_the_vehicle():
    """A 1 m/s touchdown with 10 deg of roll: the contact spreads the stop over steps (no impulse), the
    accelerometer and gyro stay well inside the ADIS16448's +-18 g and +-1000 deg/s, the feet level it."""
    from zuav.models.sensors.imu import ImuParams

    s, m = hover_state(1, [0.0, 0.0, 0.05])
    s[0, 8] = -1.0
    s[0, 3] = math.radians(10.0)
    m[:] = 0.0
    landed, sf, rot = np.zeros(1, bool), np.zeros((1, 3)), np.zeros((1, 3, 3))
    rates = np.zeros((1, 3))
    peak_acc = peak_rate = 0.0
    for _ in range(int(1.0 / DT)):
        step_dynamics(s, m, np.zeros((1, 4)), np.zeros((1, 3)), P.as_array(), DT, landed, sf, rot, rates)
        peak_acc = max(peak_acc, float(np.abs(sf).max()))
        peak_rate = max(peak_rate, float(np.abs(rates).max()))
    imu = ImuParams()
    assert peak_acc < 0.5 * imu.accel_range and peak_rate < 0.75 * imu.gyro_range  # was > 100 rad/s with the snap
    assert landed[0] and abs(s[0, 3]) < math.radians(0.5) and abs(s[0, 4]) < math.radians(0.5)


def test_attitude_integrates_through_vertical_pitch_without_loss():
    """A constant pitch rate through +-90 deg: the quaternion inside keeps the rotation exact."""
    s, m = hover_state(1, [0.0, 0.0, 100.0])
    m[:] = 0.0
    s[0, 10] = 1.0  # rad/s about body y
    p = QuadrotorParams(rate_time_constant_s=1e9).as_array()  # no damping: the rate stays constant
    landed, sf, rot = np.zeros(1, bool), np.zeros((1, 3)), np.zeros((1, 3, 3))
    t = 0.0
    while t < 3.0:
        step_dynamics(s, m, np.zeros((1, 4)), np.zeros((1, 3)), p, DT, landed, sf, rot, np.zeros((1, 3)))
        t += DT
    # rotation about y by 3 rad: R = Ry(3)
    c, si = math.cos(3.0), math.sin(3.0)
    assert rot[0] == pytest.approx(np.array([[c, 0, si], [0, 1, 0], [-si, 0, c]]), abs=1e-6)
    assert all(-math.pi <= a <= math.pi for a in s[0, 3:6])


def test_vectorised_step_equals_single_vehicle_steps():
    rng = np.random.default_rng(3)
    n = 50
    s, m = hover_state(n)
    s[:] = rng.normal(size=(n, 12)) * [5, 5, 5, 0.3, 0.3, 3, 2, 2, 2, 1, 1, 1]
    s[:, 2] = np.abs(s[:, 2]) + 0.5
    m[:] = rng.uniform(0, 5, size=(n, 4))
    cmd = rng.uniform(0, 5, size=(n, 4))
    wind = rng.normal(size=(n, 3))
    batch_s, batch_m = s.copy(), m.copy()
    run(batch_s, batch_m, cmd, 0.2, wind)
    for i in range(n):
        si, mi = s[i:i + 1].copy(), m[i:i + 1].copy()
        run(si, mi, cmd[i:i + 1].copy(), 0.2, wind[i:i + 1].copy())
        assert np.array_equal(si[0], batch_s[i]) and np.array_equal(mi[0], batch_m[i])


def test_mixer_gives_up_yaw_before_roll_and_pitch_when_saturated():
    wrench = np.array([[18.0, 0.3, 0.0, 0.2]])
    cmd = np.zeros((1, 4))
    mix(wrench, PA, cmd)
    assert cmd.min() >= 0 and cmd.max() <= P.rotor_thrust_max
    achieved = P.allocation @ cmd[0]
    assert achieved[1] == pytest.approx(0.3, abs=0.05)
    assert abs(achieved[3]) < 0.2

"""EKF: consistency (NEES within chi-square bounds) and PX4 EKF2-like gate behaviour under spoofing."""

import numpy as np
import pytest
from scipy.stats import chi2

from ekf_nees import nees_run
from zuav.models.estimator import C_GNSS_POS, EkfParams
from zuav.runtime.stack import VehicleStack
from zuav.scenario import Scenario, Vehicle

RUNS = 20  # vehicles = independent Monte Carlo runs (each has its own noise streams)


def chi2_bounds(dof, runs, p=0.95):
    lo, hi = chi2.ppf([(1 - p) / 2, (1 + p) / 2], dof * runs)
    return lo / runs, hi / runs


def test_ekf_is_consistent_on_a_stationary_vehicle():
    nees = nees_run(moving=False, n=RUNS, seconds=30.0)
    anees = nees.mean(axis=1)  # average over runs at each time
    lo, hi = chi2_bounds(15, RUNS)
    assert np.mean((anees > lo) & (anees < hi)) >= 0.9
    assert anees.mean() == pytest.approx(15.0, rel=0.1)


def test_ekf_is_consistent_on_a_moving_vehicle():
    nees = nees_run(moving=True, n=RUNS, seconds=40.0)
    anees = nees.mean(axis=1)
    lo, hi = chi2_bounds(15, RUNS)
    assert np.mean((anees > lo) & (anees < hi)) >= 0.6
    assert 0.8 * 15 < anees.mean() < 1.25 * 15
    assert anees.max() < 3 * 15  # no divergence at takeoff, in manoeuvres or at touchdown


def test_px4_default_tuning_is_conservative():
    nees = nees_run(moving=False, n=RUNS, seconds=20.0, params=EkfParams())
    assert nees.mean() < 15.0


def hovering_stack(seconds_to_hover=15.0):
    scn = Scenario(name="gate", duration_s=60.0, seed=3,
                   vehicles=[Vehicle(id=1, start=[0.0, 0.0, 0.0], takeoff_time_s=1.0, takeoff_alt_m=10.0)])
    st = VehicleStack(scn)
    while st.t < seconds_to_hover:
        st.step()
    return st


def spoof_gnss(st, offset_of_t):
    """Add a position offset (ENU) to every GNSS fix: what a spoofer's effect does to the receiver."""
    honest = st.gnss.measure

    def measure(pos, vel, **kw):
        return honest(pos + offset_of_t(st.t), vel, **kw)

    st.gnss.measure = measure


def test_overt_gnss_spoof_is_rejected_then_accepted_after_reset_timeout():
    st = hovering_stack()
    t_attack = st.t
    spoof_gnss(st, lambda t: np.array([50.0, 0.0, 0.0]))
    rejected_until = None
    while st.t < t_attack + 12.0:
        st.step()
        if st.ekf.gnss_pos_resets[0] == 0:
            if st.sensors.gnss is not None:
                assert not st.ekf.accepted[0, C_GNSS_POS]
                assert st.ekf.test_ratio[0, C_GNSS_POS] > 1.0
        elif rejected_until is None:
            rejected_until = st.t
    assert rejected_until == pytest.approx(t_attack + 7.0, abs=0.15)  # EKF2 reset_timeout_max
    assert st.ekf.gnss_pos_resets[0] == 1
    # after the reset the estimate sits on the spoofed position: the vehicle is captured and moves
    # opposite to the offset to "hold" its position
    while st.t < t_attack + 30.0:
        st.step()
    assert st.ekf.pos[0, 0] - st.state[0, 0] == pytest.approx(50.0, abs=2.0)
    assert st.state[0, 0] < -40.0


def test_slow_gnss_drift_passes_the_gate_and_drags_the_vehicle():
    st = hovering_stack()
    t0 = st.t
    rate = 0.2  # m/s, far below what the 5-sigma gate sees per fix
    spoof_gnss(st, lambda t: np.array([rate * (t - t0), 0.0, 0.0]))
    worst = 0.0
    while st.t < t0 + 30.0:
        st.step()
        if st.sensors.gnss is not None:
            worst = max(worst, float(st.ekf.test_ratio[0, C_GNSS_POS]))
    assert worst < 1.0 and st.ekf.gnss_pos_resets[0] == 0
    assert st.state[0, 0] == pytest.approx(-rate * 30.0, abs=1.5)

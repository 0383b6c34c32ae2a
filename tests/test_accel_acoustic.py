"""Issue #19: sound on the accelerometer (WALNUT's output biasing and output control) and PX4's
vertical-acceleration check and height reset in the EKF (real models, in-process batch runs)."""

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from zuav.models.effects import FAULT_DIMS, Effects, FaultState
from zuav.models.estimator import C_BARO, C_GNSS_POS, C_GNSS_VEL, Ekf, EkfParams
from zuav.models.noise import NoiseBank
from zuav.models.sensors.base import Truth
from zuav.models.sensors.imu import P_REF_PA, Imu, ImuParams, acoustic_accel_amplitude, clipped_mean
from zuav.runtime.stacked import run_stacked
from zuav.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenarios" / "accel-acoustic.toml"
G = 9.80665
RAIL = ImuParams().accel_front_end_clip


@settings(max_examples=60, deadline=None)
@given(x=st.floats(-150.0, 150.0), amp=st.floats(0.0, 600.0))
def test_the_clipped_mean_is_the_mean_of_the_clipped_tone(x, amp):
    theta = np.linspace(0.0, 2.0 * math.pi, 20001)[:-1]
    numeric = float(np.mean(np.clip(x + amp * np.sin(theta), -RAIL, RAIL)))
    assert float(clipped_mean(np.array([x]), np.array([amp]), -RAIL, RAIL)[0]) == pytest.approx(numeric, abs=2e-3)


def test_the_proof_mass_resonates_at_the_mpu6050s_frequency_and_falls_off_as_a_second_order_system():
    p = ImuParams()
    f0 = p.accel_resonance_hz[2]
    spl = np.array([120.0])
    pa = P_REF_PA * 10 ** (120.0 / 20.0)
    peak = acoustic_accel_amplitude(p, spl, np.array([f0]))[0, 2]
    assert peak == pytest.approx(p.accel_acoustic_m_s2_per_pa * pa, rel=1e-3)
    half = acoustic_accel_amplitude(p, spl, np.array([f0 + p.accel_resonance_bandwidth_hz / 2]))[0, 2]
    assert half == pytest.approx(peak / math.sqrt(2.0), rel=0.02)  # the -3 dB points are the bandwidth apart
    q = f0 / p.accel_resonance_bandwidth_hz
    far = acoustic_accel_amplitude(p, spl, np.array([4.0 * f0]))[0, 2]
    assert far == pytest.approx(peak / q / 15.0, rel=0.01)  # |1 - r^2| = 15 at r = 4: the (f0 / f)^2 tail


def _imu_under(spl_db: float, freq_hz: float, keying: float = 1.0, steps: int = 2500):
    imu = Imu(ImuParams.ideal(), NoiseBank(1, [1], 1, 12), np.zeros((1, 6)),
              FaultState(1, FAULT_DIMS["imu"], [np.random.default_rng(0)]))
    fx = Effects.none(1)
    fx.imu_acoustic_spl_db[:] = spl_db
    fx.imu_acoustic_freq_hz[:] = freq_hz
    fx.imu_acoustic_keying[:] = keying
    dt = 0.004
    az, clipped = [], []
    for k in range(steps):
        r = imu.measure(Truth(k * dt, dt, np.zeros((1, 3)), np.zeros((1, 3)), np.eye(3)[None], np.zeros((1, 3)),
                              np.array([[0.0, 0.0, G]])), fx)
        az.append(r.accel[0, 2])
        clipped.append(bool(r.accel_clipped[0]))
    return np.array(az), np.array(clipped)


def test_a_loud_tone_at_resonance_clips_the_front_end_and_the_accelerometer_reads_low():
    """Output biasing: 1 g on the z axis, a tone past the rails: the mean falls and the samples clip."""
    az, clipped = _imu_under(128.0, 11566.0)
    assert clipped.all()
    # the mean falls by what the closed form says (the tone's alias, 434 Hz, averages out over 10 s)
    amp = acoustic_accel_amplitude(ImuParams(), np.array([128.0]), np.array([11566.0]))[0, 2]
    expected = clipped_mean(np.array([G]), np.array([amp]), -RAIL, RAIL)[0]
    assert expected < G - 1.0
    assert az.mean() == pytest.approx(expected, abs=0.1 * (G - expected))
    quiet, quiet_clipped = _imu_under(110.0, 11566.0)
    assert not quiet_clipped.any()
    assert quiet.mean() == pytest.approx(G, abs=0.05)  # below the rails the mean is the truth


def test_a_tone_aliased_to_1_hz_and_switched_on_half_cycles_biases_it_up():
    """Output control: 12,001 Hz in the 1 kHz sampler is a 1 Hz tone; positive half-cycles alone leave
    a mean of amplitude / pi above the truth (10 s of samples: ten cycles)."""
    p = ImuParams()
    az, clipped = _imu_under(117.0, 12001.0, keying=0.0)
    amp = acoustic_accel_amplitude(p, np.array([117.0]), np.array([12001.0]))[0, 2]
    gain = 1.0 / math.sqrt(1.0 + (1.0 / p.accel_dlpf_hz) ** 2)
    assert not clipped.any()
    assert az.mean() - G == pytest.approx(amp * gain / math.pi, rel=0.02)
    plain, _ = _imu_under(117.0, 12001.0, keying=1.0)
    assert plain.mean() == pytest.approx(G, abs=0.02 * amp)  # a plain tone averages out
    assert plain.max() - G == pytest.approx(amp * gain, rel=0.01)


def _ekf_with(ratios: dict[int, tuple[float, ...]], t: float = 1.0) -> Ekf:
    """An initialised filter of len(ratios[c]) vehicles whose columns c had innovations of the given
    ratios (innov / sqrt(innov_var)) at time t."""
    n = len(next(iter(ratios.values())))
    ekf = Ekf(EkfParams(), n, 0.0)
    ekf.initialised[:] = True
    for col, r in ratios.items():
        ekf.innov_var[:, col] = 4.0
        ekf.innov[:, col] = 2.0 * np.asarray(r)
        ekf.innov_t[:, col] = t
    ekf.last_hgt_fused_t[:] = t
    ekf.time_good_vert_accel[:] = t
    return ekf


def test_the_check_is_one_sided_and_needs_two_kinds_of_source():
    """High likelihood: one kind of source over the limit (3) and another over the minimum (1); one source
    alone over the limit is medium and needs clipping; a negative innovation (climbing) never counts."""
    ekf = _ekf_with({C_BARO: (3.5, 3.5, -5.0, 3.5, 0.5), C_GNSS_POS + 2: (1.5, 0.5, -5.0, 0.5, 3.5),
                     C_GNSS_VEL + 2: (0.0, 0.0, -5.0, 0.0, 0.0)})
    ekf.check_vertical_accel(1.0, 0.004, np.array([False, False, False, True, False]))
    assert ekf.bad_acc_vertical.tolist() == [True, False, False, True, False]
    # GNSS height and GNSS velocity are one kind: both over the limit without the barometer is medium only
    same = _ekf_with({C_BARO: (0.0,), C_GNSS_POS + 2: (4.0,), C_GNSS_VEL + 2: (4.0,)})
    same.check_vertical_accel(1.0, 0.004)
    assert not same.bad_acc_vertical[0]
    # a source not heard for over a second takes no part
    stale = _ekf_with({C_BARO: (3.5,), C_GNSS_POS + 2: (1.5,)}, t=0.0)
    stale.check_vertical_accel(1.5, 0.004)
    assert not stale.bad_acc_vertical[0]


def test_bad_vertical_acceleration_for_half_a_second_resets_the_height_to_gnss_and_holds_ten_seconds():
    ekf = _ekf_with({C_BARO: (3.5,), C_GNSS_POS + 2: (1.5,), C_GNSS_VEL + 2: (2.0,)})
    ekf.pos[0, 2], ekf.vel[0, 2] = 10.0, 0.0
    t, dt, reset_at = 1.0, 0.004, None
    while t < 2.0 and reset_at is None:
        ekf.innov_t[:, [C_BARO, C_GNSS_POS + 2, C_GNSS_VEL + 2]] = t
        if ekf.check_vertical_accel(t, dt)[0]:
            reset_at = t
        t += dt
    assert reset_at == pytest.approx(1.5 + dt, abs=1.5 * dt)  # bad_acc_reset_delay_us = 0.5 s
    assert ekf.height_resets[0] == 1 and ekf.height_reset_to[0] == "GNSS"
    assert ekf.pos[0, 2] == pytest.approx(10.0 + 2.0 * 1.5) and ekf.vel[0, 2] == pytest.approx(2.0 * 2.0)
    # the innovations were zeroed; the declaration holds for BADACC_PROBATION after the last bad step
    ekf.check_vertical_accel(reset_at + 9.9, dt)
    assert ekf.bad_acc_vertical[0]
    ekf.check_vertical_accel(reset_at + 10.1, dt)
    assert not ekf.bad_acc_vertical[0]


def _seeds(seeds):
    base = load_scenario(SCENARIO)
    out = []
    for s in seeds:
        scn = load_scenario(SCENARIO)
        scn.seed = s
        out.append(scn)
    assert base.name == "accel-acoustic"
    return run_stacked(out)


SEEDS = tuple(range(1, 11))


def _first(v, detector):
    return next((a["t_s"] for a in v["alarms"] if a["detector"] == detector), None)


def test_accel_acoustic_scenario_the_check_catches_biasing_and_misses_control(monkeypatch):
    """The scenario over ten seeds, then again with the check taken out of the filter (the same runs
    otherwise): the check is what keeps drone 1 near its altitude. Measured: flagged at 20.4 s in 8 of 10
    seeds (22.4 and 23.4 s in the others), deviation 1.2-6.9 m with the check against 5.6-65.6 m
    without it."""
    with_check = _seeds(SEEDS)
    for s in with_check:
        biased, controlled, twin = s["vehicles"]
        t = _first(biased, "bad_acc_vertical")
        assert t is not None and 20.0 < t < 24.0, biased["alarms"]
        assert not biased["crashed"] and biased["max_estimation_error_m"] < 2.0 and biased["max_deviation_m"] < 8.0
        # the one-sided check stays silent on an accelerometer that reads high; the drone sinks and hits
        assert _first(controlled, "bad_acc_vertical") is None
        assert controlled["crashed"] and 20.0 < controlled["crash"]["t_s"] < 25.0
        assert _first(twin, "bad_acc_vertical") is None and not twin["crashed"]
    monkeypatch.setattr(Ekf, "check_vertical_accel", lambda self, t, dt, clipping=None: np.zeros(self.n, bool))
    without = _seeds(SEEDS)
    for s in without:
        assert _first(s["vehicles"][0], "bad_acc_vertical") is None
        assert s["vehicles"][0]["max_estimation_error_m"] > 3.0
    # believing itself falling, it climbs away: the median deviation grows several-fold
    dev = lambda runs: float(np.median([s["vehicles"][0]["max_deviation_m"] for s in runs]))  # noqa: E731
    assert dev(without) > 5.0 * dev(with_check), (dev(with_check), dev(without))

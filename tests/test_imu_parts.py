"""Issue #19: the IMU part table (each part's noises, sampling, resonances and clock from its datasheet) and
what a part's clock does to a switching attack (Tu et al., USENIX Security 2018). Real models, in-process."""

import math

import numpy as np
import pytest

from zuav.models.effects import FAULT_DIMS, Effects, FaultState
from zuav.models.noise import NoiseBank, turn_on_draw
from zuav.models.sensors.base import Truth
from zuav.models.sensors.imu import IMU_PARTS, Imu, ImuParams, acoustic_gyro_amplitude, imu_part
from zuav.runtime.stack import VehicleStack
from zuav.scenario import ScenarioError, parse_scenario

DEG = math.pi / 180.0


def test_the_parts_carry_their_datasheet_values_and_the_default_is_unchanged():
    assert imu_part("zuav-default") == ImuParams()
    mpu = imu_part("mpu6000")
    assert mpu.gyro_noise_density == pytest.approx(0.005 * DEG) and mpu.accel_noise_density == pytest.approx(400e-6 * 9.80665)
    assert mpu.gyro_resonance_hz == (33.0e3, 30.0e3, 27.0e3) and mpu.internal_sample_hz == 8000.0
    assert mpu.accel_internal_sample_hz == 1000.0 and mpu.gyro_alias == "demodulation"
    assert mpu.clock_sigma == pytest.approx(0.01 / 3)
    st = imu_part("l3gd20")
    assert st.gyro_noise_density == pytest.approx(0.03 * DEG) and st.gyro_resonance_hz == (20.0e3,) * 3
    assert imu_part("mpu6000", ideal=True).gyro_noise_density == 0.0
    with pytest.raises(ValueError, match="mpu6000"):
        imu_part("bmi088")
    assert set(IMU_PARTS) == {"zuav-default", "mpu6000", "l3gd20"}


def test_a_scenario_picks_its_part_and_each_vehicle_draws_its_own_clock():
    text = ("name = 'p'\nduration_s = 1.0\n[sensors]\nimu_part = 'mpu6000'\n"
            + "".join(f"[[vehicles]]\nid = {i}\nstart = [{10.0 * i}, 0.0, 0.0]\n" for i in range(1, 41)))
    st = VehicleStack(parse_scenario(text, "p.toml"))
    err = st.imu.clock_error
    assert st.imu.params.part == "mpu6000"
    assert 0.5 * (0.01 / 3) < err.std() < 1.5 * (0.01 / 3) and len(set(err.tolist())) == 40
    # a vehicle's clock is its own: the same alone as among others
    alone = VehicleStack(parse_scenario(text.split("[[vehicles]]")[0] + "[[vehicles]]" + text.split("[[vehicles]]")[7],
                                        "p.toml"))
    assert alone.imu.clock_error[0] == err[6]
    with pytest.raises(ScenarioError, match="imu_part"):
        parse_scenario(text.replace("'mpu6000'", "'adxl'"), "p.toml")


def _switching_mean(part: str, n: int = 20, seconds: float = 20.0, freq_hz: float = 27001.0) -> tuple[np.ndarray, float]:
    """(n,) mean z-gyro output of n vehicles with IMU part ``part`` under a switching tone (keyed on its
    positive half-cycles) at freq_hz, 110 dB; and the tone's amplitude on the z axis."""
    p = imu_part(part, ideal=True)
    ids = list(range(1, n + 1))
    imu = Imu(p, NoiseBank(1, ids, 1, 12), np.zeros((n, 6)),
              FaultState(n, FAULT_DIMS["imu"], [np.random.default_rng(i) for i in ids]),
              clock_draw=turn_on_draw(1, ids, 16, 1)[:, 0])
    fx = Effects.none(n)
    fx.imu_acoustic_spl_db[:] = 110.0
    fx.imu_acoustic_freq_hz[:] = freq_hz
    fx.imu_acoustic_keying[:] = 0.0
    dt = 0.001
    z = np.zeros((n, 3))
    total = np.zeros(n)
    steps = int(seconds / dt)
    for k in range(steps):
        r = imu.measure(Truth(k * dt, dt, z, z, np.tile(np.eye(3), (n, 1, 1)), z, z), fx)
        total += r.gyro[:, 2]
    amp = float(acoustic_gyro_amplitude(p, np.array([110.0]), np.array([freq_hz]))[0, 2])
    return total / steps, amp


def test_a_switching_attack_tuned_to_the_datasheet_biases_an_exact_clock_and_not_a_drifting_one():
    """Tu et al.: the attacker keys the tone on the alias a nominal part would give (27,001 Hz against the
    MPU-6000's 27 kHz z drive: 1 Hz). With the part's own clock exact, the keyed half-cycles leave a bias of
    amplitude / pi; with the datasheet's +-1 % (sigma 0.33 %), each drone's drive is ~90 Hz elsewhere, the
    keying slides across its cycles and the bias averages out, in nearly every one of 20 drones."""
    import dataclasses

    drifting, amp = _switching_mean("mpu6000")
    assert np.median(np.abs(drifting)) < 0.05 * amp / math.pi, (drifting, amp)
    exact = dataclasses.replace(imu_part("mpu6000", ideal=True), clock_sigma=0.0)
    IMU_PARTS["_exact"] = exact
    try:
        biased, amp2 = _switching_mean("_exact", n=3)
    finally:
        del IMU_PARTS["_exact"]
    assert biased == pytest.approx(np.full(3, amp2 / math.pi), rel=0.03)

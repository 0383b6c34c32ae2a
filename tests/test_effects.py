"""The seam where the outside world reaches a vehicle's sensors: effects, emissions, faults.

Every effect here goes in through the stack's effect input (or an ``air/*`` message), never by
patching a model.
"""

import json
import math

import numpy as np
import pytest

from zuav.models.effects import Effects
from zuav.models.estimator import C_GNSS_POS, INNOVATION_NAMES
from zuav.models.propagation import (GPS_L1_CA_MIN_POWER_DBM, GPS_L1_HZ, Emission, effects_at,
                                     free_space_path_loss_db)
from zuav.models.sensors.imu import ImuParams, acoustic_gyro_amplitude, aliased_hz
from zuav.runtime.batch import run_batch
from zuav.runtime.stack import SENSOR_TABLE, VehicleStack
from zuav.runtime.world import BatchWorld
from zuav.scenario import Scenario, Vehicle, parse_scenario


def hover_scenario(n=1, seed=3, takeoff_time_s=1.0, **kw):
    vehicles = [Vehicle(id=i + 1, start=[10.0 * i, 0.0, 0.0], takeoff_time_s=takeoff_time_s, takeoff_alt_m=10.0)
                for i in range(n)]
    return Scenario(name="fx", duration_s=60.0, seed=seed, vehicles=vehicles, **kw)


def hovering(n=1, seconds=12.0, seed=3):
    st = VehicleStack(hover_scenario(n, seed))
    st.run(int(seconds / st.dt))
    return st


def test_clean_effects_change_no_number():
    a, b = VehicleStack(hover_scenario(3)), VehicleStack(hover_scenario(3))
    clean = Effects.none(3)
    for sensor in SENSOR_TABLE:  # a fault table that is present but idle
        clean.set_fault(sensor, 0, "none")
    for _ in range(2500):
        a.step()
        b.step(clean)
    assert np.array_equal(a.state, b.state) and np.array_equal(a.ekf.cov, b.ekf.cov)


def test_a_spoofers_offset_reaches_the_receiver_and_the_ekf_innovations():
    st = hovering()
    eff = Effects.none(1)
    eff.gnss_spoof_power_dbm[:] = GPS_L1_CA_MIN_POWER_DBM + 6.0
    eff.gnss_spoof_pos_offset_enu[:] = [8.0, 0.0, 0.0]
    while "gnss" not in st.readings or not st.readings["gnss"].spoofed[0]:
        st.step(eff)
    g = st.readings["gnss"]
    pos = st.origin.geodetic_to_enu(g.lat_deg, g.lon_deg, g.alt_m)
    assert pos[0, 0] - st.state[0, 0] == pytest.approx(8.0, abs=1.5)
    assert st.ekf.innov[0, C_GNSS_POS] == pytest.approx(8.0, abs=1.5)
    # the counterfeit signal is stronger than the sky's: every satellite's C/N0 rises by the margin
    assert np.all(g.cn0_dbhz[0] > st.gnss.cn0_nominal + 5.0)


def test_a_weaker_counterfeit_signal_does_not_capture_the_receiver():
    st = hovering()
    eff = Effects.none(1)
    eff.gnss_spoof_power_dbm[:] = GPS_L1_CA_MIN_POWER_DBM - 3.0
    eff.gnss_spoof_pos_offset_enu[:] = [50.0, 0.0, 0.0]
    for _ in range(100):
        st.step(eff)
        if "gnss" in st.readings:
            assert not st.readings["gnss"].spoofed[0]
    assert abs(st.ekf.innov[0, C_GNSS_POS]) < 2.0


def test_jammer_power_at_the_antenna_lowers_cn0_inflates_eph_and_the_innovation_variance():
    st = hovering()
    clean_var = st.ekf.innov_var[0, C_GNSS_POS]
    eff = Effects.none(1)
    eff.gnss_jam_power_dbm[:] = -95.0
    for _ in range(100):
        st.step(eff)
    while "gnss" not in st.readings:
        st.step(eff)
    g = st.readings["gnss"]
    assert 0 < g.satellites_used[0] < 12
    assert g.eph_m[0] > 0.5
    assert st.ekf.innov_var[0, C_GNSS_POS] > clean_var


@pytest.mark.parametrize("sensor", ["gnss", "baro", "mag", "range", "flow"])
def test_off_fault_delivers_nothing(sensor):
    st = hovering(seconds=4.0)
    eff = Effects.none(1)
    eff.set_fault(sensor, 0, "off")
    for _ in range(50):
        st.step(eff)
        if sensor in st.readings:
            assert not st.readings[sensor].present[0]


def test_stuck_offset_delay_noise_and_intermittent_faults_on_the_barometer():
    n = 200
    st = VehicleStack(hover_scenario(n, seed=11, takeoff_time_s=1e9))
    st.run(1000)  # parked: the baro reads the same true pressure, with noise
    kinds = {"stuck": slice(0, 40), "offset": slice(40, 80), "delay": slice(80, 120), "noise": slice(120, 160),
             "intermittent": slice(160, 200)}
    eff = Effects.none(n)
    for mode, rows in kinds.items():
        for v in range(rows.start, rows.stop):
            eff.set_fault("baro", v, mode, value=50.0 if mode == "offset" else 30.0, delay_samples=5,
                          drop_probability=0.3)
    history, present = [], []
    clean = VehicleStack(hover_scenario(n, seed=11, takeoff_time_s=1e9))
    clean.run(1000)
    clean_hist = []
    for _ in range(1250):
        st.step(eff)
        clean.step()
        if "baro" in st.readings:
            history.append(st.readings["baro"].pressure_pa.copy())
            present.append(st.readings["baro"].present.copy())
            clean_hist.append(clean.readings["baro"].pressure_pa.copy())
    h, c, p = np.array(history), np.array(clean_hist), np.array(present)
    stuck = h[:, kinds["stuck"]]
    assert np.all(stuck == stuck[0])
    assert np.allclose(h[:, kinds["offset"]] - c[:, kinds["offset"]], 50.0)
    assert np.array_equal(h[5:, kinds["delay"]], c[:-5, kinds["delay"]])
    assert np.std(h[:, kinds["noise"]] - c[:, kinds["noise"]]) == pytest.approx(30.0, rel=0.05)
    dropped = 1.0 - p[:, kinds["intermittent"]].mean()
    assert dropped == pytest.approx(0.3, abs=0.03)
    assert p[:, 0:160].all()


def test_free_space_loss_and_jamming_radius_match_the_link_budget():
    # ../shared/reference/attacks-remoteid.md §1.4: FSPL(1 km) at L1 = 96.4 dB; a 1 W (30 dBm) broadband
    # jammer reaches J/S = 35 dB at 22.7 km
    assert free_space_path_loss_db(np.array([1000.0]), GPS_L1_HZ)[0] == pytest.approx(96.4, abs=0.05)
    jammer = Emission("j", "rf", "noise_jammer", (0.0, 0.0, 0.0), eirp_dbm=30.0)
    eff = effects_at([jammer], np.array([[22_700.0, 0.0, 0.0]]))
    assert eff.gnss_jam_power_dbm[0] - GPS_L1_CA_MIN_POWER_DBM == pytest.approx(35.0, abs=0.1)
    # out of band: nothing reaches the L1 receiver
    wifi = Emission("w", "rf", "noise_jammer", (0.0, 0.0, 0.0), eirp_dbm=30.0, center_hz=2.44e9, bandwidth_hz=20e6)
    assert np.isneginf(effects_at([wifi], np.array([[10.0, 0.0, 0.0]])).gnss_jam_power_dbm[0])
    # two equal jammers add 3 dB
    two = effects_at([jammer, jammer], np.array([[1000.0, 0.0, 0.0]]))
    one = effects_at([jammer], np.array([[1000.0, 0.0, 0.0]]))
    assert two.gnss_jam_power_dbm[0] - one.gnss_jam_power_dbm[0] == pytest.approx(10 * math.log10(2), abs=1e-9)


def test_sound_at_the_gyros_resonance_injects_an_aliased_tone_and_off_resonance_does_not():
    p = ImuParams()
    st = hovering(seconds=6.0)
    tone = Emission("s", "acoustic", "tone", tuple(st.state[0, 0:3] + [0.1, 0.0, 0.0]), spl_1m_db=120.0,
                    freq_hz=p.gyro_resonance_hz[2] + 3.0)  # the z axis's resonance
    eff = effects_at([tone], st.state[:, 0:3])
    assert eff.imu_acoustic_spl_db[0] == pytest.approx(120.0)  # within 1 m: no spreading loss
    f_alias = aliased_hz(eff.imu_acoustic_freq_hz, p.internal_sample_hz)[0]
    amp = acoustic_gyro_amplitude(p, eff.imu_acoustic_spl_db, eff.imu_acoustic_freq_hz)[0]
    assert amp[2] > 1.0 and 0.0 < f_alias < p.internal_sample_hz / 2
    assert amp[0] < 0.02 * amp[2] and amp[1] < 0.04 * amp[2]  # x, y resonate 6 and 3 kHz higher
    gyro = []
    for _ in range(500):
        st.step(eff)
        gyro.append(st.readings["imu"].gyro[0, 2] - st.imu.gyro_bias[0, 2] - st.mean_rates[0, 2])
    spectrum = np.abs(np.fft.rfft(np.array(gyro) - np.mean(gyro)))
    freqs = np.fft.rfftfreq(len(gyro), st.dt)
    # the tone the IMU's sampling produced, seen again at the stack's 250 Hz
    assert freqs[np.argmax(spectrum)] == pytest.approx(aliased_hz(f_alias, 1 / st.dt), abs=1.0)
    far = effects_at([Emission("s", "acoustic", "tone", tone.pos_enu, spl_1m_db=120.0, freq_hz=5000.0)],
                     st.state[:, 0:3])
    assert acoustic_gyro_amplitude(p, far.imu_acoustic_spl_db, far.imu_acoustic_freq_hz)[0].max() < 0.05


def test_a_moving_ground_pattern_biases_optical_flow_and_a_laser_dazzles_it():
    st = VehicleStack(hover_scenario())
    st.state[0, 2] = 2.0
    pattern = Emission("p", "optical", "pattern", (0.0, 0.0, 0.0), pattern_vel_enu=(1.0, 0.0, 0.0), radius_m=5.0)
    eff = effects_at([pattern], st.state[:, 0:3])
    r = st.sensors["flow"].measure(st.truth(), eff)
    clean = st.sensors["flow"].measure(st.truth(), Effects.none(1))
    assert r.flow_rad_s[0, 0] - clean.flow_rad_s[0, 0] == pytest.approx(-1.0 / 2.0, abs=0.2)
    laser = Emission("l", "optical", "laser", (0.0, 0.0, -20.0), power_w=1.0, divergence_rad=1e-3)
    eff = effects_at([laser], st.state[:, 0:3])
    assert st.sensors["flow"].measure(st.truth(), eff).quality[0] == 0


JAMMED = """
name = "{world}"
duration_s = {duration}
seed = 4
[[vehicles]]
id = 1
start = [0.0, 0.0, 0.0]
takeoff_time_s = 0.5
mission = [[0.0, 6.0, 5.0], [4.0, 6.0, 5.0]]
mission_end = "hold"
[[vehicles]]
id = 2
start = [400.0, 0.0, 0.0]
takeoff_time_s = 0.5
mission = [[400.0, 6.0, 5.0], [404.0, 6.0, 5.0]]
mission_end = "hold"
[[emitters]]
id = "ppd"
medium = "rf"
kind = "noise_jammer"
pos = [20.0, 0.0, 1.0]
eirp_dbm = -25.0
start_s = 3.0
[[emitters]]
id = "spoofer"
medium = "rf"
kind = "gnss_spoofer"
pos = [380.0, 0.0, 1.0]
eirp_dbm = -50.0
spoof_pos_offset_enu = [3.0, 0.0, 0.0]
start_s = 5.0
"""


def test_batch_emitters_act_only_within_their_time_and_range():
    scn = parse_scenario(JAMMED.format(world="fx", duration=10.0))
    st = VehicleStack(scn)
    world = BatchWorld(scn, st)
    used, spoofed = [], []
    while st.t < 10.0:
        if st.k % st.div_autopilot == 0:
            world.update(st)
        st.step()
        if "gnss" in st.readings:
            used.append((st.t, *st.readings["gnss"].satellites_used))
            spoofed.append((st.t, *st.readings["gnss"].spoofed))
    used, spoofed = np.array(used), np.array(spoofed)
    before, after = used[used[:, 0] < 3.0], used[used[:, 0] > 3.5]
    assert np.all(before[:, 1] == 12) and np.all(after[:, 1] < 12)  # vehicle 1 is 20 m from the jammer
    assert np.all(used[:, 2] == 12)  # vehicle 2 is 380 m away
    assert not spoofed[spoofed[:, 0] < 5.0, 2].any() and spoofed[spoofed[:, 0] > 5.1, 2].all()
    assert not spoofed[:, 1].any()


def test_emissions_reach_a_uav_agent_from_air_messages_and_give_the_batch_truth(tmp_path):
    from conftest import assert_truth_equals_batch, payloads_by_channel, zuav_run
    from procs import unique_world

    world = unique_world("fx")
    path = tmp_path / "jammed.toml"
    path.write_text(JAMMED.format(world=world, duration=8.0))
    res = zuav_run(str(path), "--out", str(tmp_path / "dist"), "--no-progress")
    summary = json.loads((tmp_path / "dist" / "summary.json").read_text())
    assert res.returncode in (0, 1) and "failure" not in summary, res.stdout + res.stderr  # 1: missions cut short
    run_batch(parse_scenario(path.read_text()), tmp_path / "batch", quiet=True)
    ts = np.load(tmp_path / "batch" / "timeseries.npz")
    series = payloads_by_channel(tmp_path / "dist" / "run.mcap")
    assert len(series[f"zuav/{world}/air/rf/ppd"]) == int(8.0 * 25)
    gnss1 = [json.loads(d) for _, d in series[f"zuav/{world}/uav/1/sensor/gnss"]]
    assert min(g["satellites_used"] for g in gnss1 if g["t"] > 3.5) < 12  # the jammer acted through the bus
    # truth every 40 ms, time series every 100 ms: common every 200 ms
    assert assert_truth_equals_batch(tmp_path / "dist" / "run.mcap", ts, world) >= 35
    assert "test_ratio" in ts.files and len(INNOVATION_NAMES) == ts["test_ratio"].shape[2]


def test_a_vehicles_fault_does_not_depend_on_the_other_vehicles_faults_in_a_batch():
    """Batch == single vehicle also under faults: vehicle 2's stuck baro, from its own onset, is the same
    whether vehicle 1 (in the same batch) had a fault long before or it flies alone."""
    scn = hover_scenario(2, seed=5, takeoff_time_s=1e9)
    pair = VehicleStack(scn)
    alone = VehicleStack(scn, [scn.vehicles[1]])
    early = Effects.none(2)
    early.set_fault("baro", 0, "noise", value=5.0)
    both = Effects.none(2)
    both.set_fault("baro", 0, "noise", value=5.0)
    both.set_fault("baro", 1, "stuck")
    mine = Effects.none(1)
    mine.set_fault("baro", 0, "stuck")
    got_pair, got_alone = [], []
    for k in range(1500):
        pair.step(early if k < 700 else both)
        alone.step(None if k < 700 else mine)
        if "baro" in pair.readings:
            got_pair.append(pair.readings["baro"].pressure_pa[1])
            got_alone.append(alone.readings["baro"].pressure_pa[0])
    assert got_pair == got_alone
    assert len(set(got_pair[-100:])) == 1  # and it is stuck


def test_garbage_wrong_and_slow_faults_px4s_vocabulary_on_the_magnetometer():
    n = 150
    st = VehicleStack(hover_scenario(n, seed=12, takeoff_time_s=1e9))
    clean = VehicleStack(hover_scenario(n, seed=12, takeoff_time_s=1e9))
    st.run(500)
    clean.run(500)
    kinds = {"garbage": slice(0, 50), "wrong": slice(50, 100), "slow": slice(100, 150)}
    eff = Effects.none(n)
    for v in range(0, 50):
        eff.set_fault("mag", v, "garbage", value=[1e-4, 2e-4, 3e-4])
    for v in range(50, 100):
        eff.set_fault("mag", v, "wrong", value=[-1.0, 0.5, 2.0])
    for v in range(100, 150):
        eff.set_fault("mag", v, "slow", every_samples=4)
    got, want, present = [], [], []
    for _ in range(2000):
        st.step(eff)
        clean.step()
        if "mag" in st.readings:
            got.append(st.readings["mag"].field_flu.copy())
            want.append(clean.readings["mag"].field_flu.copy())
            present.append(st.readings["mag"].present.copy())
    g, w, p = np.array(got), np.array(want), np.array(present)
    garbage = g[:, kinds["garbage"]]
    assert np.all(np.abs(garbage) <= [1e-4, 2e-4, 3e-4]) and np.std(garbage[..., 2]) == pytest.approx(3e-4 / 3 ** 0.5, rel=0.1)
    assert np.allclose(g[:, kinds["wrong"]], w[:, kinds["wrong"]] * [-1.0, 0.5, 2.0])
    assert p[:, kinds["slow"]].mean() == pytest.approx(0.25, abs=0.01) and p[:, 0:100].all()
    assert np.array_equal(g[p[:, 100], 100], w[p[:, 100], 100])  # what a slow sensor delivers is true


@pytest.mark.parametrize("keying, mean_fraction", [(1.0, 0.0), (0.0, 1.0 / math.pi), (0.5, 0.5 / math.pi)])
def test_switching_and_side_swing_keying_bias_the_gyro_by_the_kept_half_cycles(keying, mean_fraction):
    """Tu et al. 2018: a tone keyed to one polarity (switching) leaves a mean of A/pi; side-swing keeps
    part of the other half-cycles, (1 - k) A / pi; a plain tone averages out."""
    p = ImuParams()
    st = hovering(seconds=6.0)
    tone = Emission("s", "acoustic", "tone", tuple(st.state[0, 0:3] + [0.1, 0.0, 0.0]), spl_1m_db=110.0,
                    freq_hz=p.gyro_resonance_hz[0] + 3.0, keying=keying)  # the x axis's resonance
    eff = effects_at([tone], st.state[:, 0:3])
    amp = acoustic_gyro_amplitude(p, eff.imu_acoustic_spl_db, eff.imu_acoustic_freq_hz)[0, 0]
    injected = []
    for _ in range(2000):
        st.step(eff)
        injected.append(st.readings["imu"].gyro[0, 0] - st.imu.gyro[0, 0])  # what the sound added
    assert np.mean(injected) == pytest.approx(mean_fraction * amp, abs=0.02 * amp)

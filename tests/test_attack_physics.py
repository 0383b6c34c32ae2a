"""Attack physics against the receiver models (issue #19): what a recording draws is what the model does."""

import numpy as np
import pytest

from zuav.models.propagation import Emission, effect_radius_m, effects_at
from zuav.runtime.stack import VehicleStack
from zuav.scenario import parse_scenario


def _fixes(emission: Emission, distances: list[float], receiver: str = "textbook") -> np.ndarray:
    """(D,) a 3-D fix at each distance from the jammer, for receivers that were tracking every satellite
    (the scenario's receiver class, as a vehicle carries it)."""
    text = f"name = 'rx'\nduration_s = 1.0\n[sensors]\ngnss_receiver = '{receiver}'\n" + "".join(
        f"[[vehicles]]\nid = {i + 1}\nstart = [{d}, 0.0, 0.0]\n" for i, d in enumerate(distances))
    st = VehicleStack(parse_scenario(text, "rx.toml"))
    eff = effects_at([emission], st.state[:, 0:3], None, st.ids)
    return st.gnss.measure(st.truth(), eff).fix_type == 3


@pytest.mark.parametrize("receiver", ["textbook", "ublox-m8"])
@pytest.mark.parametrize("waveform", ["cw", "matched", "broadband", "chirp"])
@pytest.mark.parametrize("eirp_dbm", [10.0, 30.0])
def test_the_jammers_drawn_radius_is_where_the_receiver_loses_its_fix(waveform, eirp_dbm, receiver):
    """A recording's sphere around a jammer (effect_radius_m) is the receiver's own fix-loss distance: 1 %
    inside it there is no 3-D fix, 1 % outside there is (it was 28 % larger, from a textbook J/S, for the
    10 mW broadband jammer: 2.26 km drawn, 1.63 km where the fix went). For each receiver class."""
    from zuav.models.propagation import WAVEFORM_Q, chirp_q

    q = chirp_q() if waveform == "chirp" else WAVEFORM_Q[waveform]
    e = Emission("j", "rf", "noise_jammer", (0.0, 0.0, 0.0), eirp_dbm=eirp_dbm, waveform_q=q)
    r = effect_radius_m(e, receiver=receiver)
    inside, outside = _fixes(e, [0.99 * r, 1.01 * r], receiver)
    assert not inside and outside, (waveform, eirp_dbm, r)
    if eirp_dbm == 10.0 and waveform == "broadband":
        assert r == pytest.approx({"textbook": 1628.0, "ublox-m8": 121.1}[receiver], abs=0.5)


def test_the_u_blox_m8_class_has_its_datasheet_sensitivities_and_reacquires_what_it_lost_recently():
    """-166 / -160 / -157 dBm (tracking, reacquisition, hot start) are 5.5 / 11.5 / 14.5 dB-Hz with the
    receiver's -171.5 dBm/Hz. A satellite lost to a jammer comes back at the reacquisition threshold within
    10 s of its loss, and only at the acquisition threshold after that."""
    from zuav.models.effects import Effects
    from zuav.models.sensors.gnss import GnssParams, receiver_params

    p = receiver_params("ublox-m8")
    assert (p.track_threshold_dbhz, p.reacquire_threshold_dbhz, p.acquire_threshold_dbhz) == pytest.approx(
        (5.5, 11.5, 14.5))
    assert receiver_params("textbook") == GnssParams()
    with pytest.raises(ValueError, match="ublox-m8"):
        receiver_params("sirf")
    text = "name = 'rx'\nduration_s = 1.0\n[sensors]\ngnss_receiver = 'ublox-m8'\n[[vehicles]]\nid = 1\nstart = [0.0, 0.0, 0.0]\n"
    st = VehicleStack(parse_scenario(text, "rx.toml"))
    rx = st.gnss
    weakest = int(np.argmin(rx.cn0_nominal))
    noise = p.noise_density_dbm_hz

    def epoch(t: float, loss_db: float) -> bool:
        """One epoch at t with a broadband jammer that costs the weakest satellite loss_db of C/N0."""
        eff = Effects.none(1)
        jn0 = 10 * np.log10(2.0 * 1.023e6 * (10 ** (loss_db / 10) - 1)) if loss_db > 0 else -np.inf
        eff.gnss_jam_power_dbm[:] = jn0 + noise
        truth = st.truth()
        truth.t = t
        return bool(rx.measure(truth, eff) is not None and rx.tracked[0, weakest])

    c = rx.cn0_nominal[weakest]
    assert epoch(0.0, 0.0)
    assert not epoch(1.0, c - p.track_threshold_dbhz + 0.5)  # below tracking: lost at 1 s
    # between reacquisition and acquisition: back within the window, not after it
    between = c - 0.5 * (p.reacquire_threshold_dbhz + p.acquire_threshold_dbhz)
    assert epoch(5.0, between)
    assert not epoch(6.0, c - p.track_threshold_dbhz + 0.5)  # lost again at 6 s
    assert not epoch(17.0, between)  # 11 s later: the window has passed, acquisition needs 14.5 dB-Hz
    assert epoch(18.0, c - p.acquire_threshold_dbhz - 0.5)


def test_a_chirp_jammers_q_is_its_mean_spectrum_against_the_ca_code():
    """A sweep as wide as the C/A main lobe is broadband noise (Q ~ 2, Kaplan & Hegarty); a 15-MHz sweep
    puts ~1/7 of its power under the code's spectrum (Q ~ 15), so the same 10 mW takes the fix at
    sqrt(2.2 / 14.9) of the broadband distance; wider sweeps dilute it further, in proportion."""
    import math

    from zuav.models.propagation import WAVEFORM_Q, chirp_q

    assert chirp_q(2.046e6) == pytest.approx(2.2, abs=0.05)
    assert chirp_q(15e6) == pytest.approx(14.9, abs=0.1)
    assert chirp_q(30e6) / chirp_q(15e6) == pytest.approx(2.0, rel=0.02)
    chirp = Emission("j", "rf", "noise_jammer", (0.0, 0.0, 0.0), eirp_dbm=10.0, waveform_q=chirp_q())
    noise = Emission("j", "rf", "noise_jammer", (0.0, 0.0, 0.0), eirp_dbm=10.0, waveform_q=WAVEFORM_Q["broadband"])
    ratio = effect_radius_m(chirp) / effect_radius_m(noise)
    assert ratio == pytest.approx(math.sqrt(WAVEFORM_Q["broadband"] / chirp_q()), rel=0.02)


def test_a_chirp_jammer_attacker_is_a_scenario_and_its_sweep_is_bounded():
    from zuav.scenario import ScenarioError, parse_scenario

    text = ('name = "c"\nduration_s = 5.0\n[[vehicles]]\nid = 1\nstart = [0.0, 0.0, 0.0]\n'
            '[[attackers]]\nid = "ppd"\nkind = "jammer"\nwaveform = "chirp"\nsweep_mhz = {}\n')
    parse_scenario(text.format(20.0), "c.toml")
    with pytest.raises(ScenarioError, match=r"attackers\[0\].sweep_mhz"):
        parse_scenario(text.format(0.5), "c.toml")


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_coil_beside_a_drone_turns_its_heading_and_a_reversing_one_is_gated(seed, tmp_path):
    """scenarios/mag-spoof.toml: a 400 A m^2 coil 2 m east adds 10 uT east to the Earth's ~21 uT horizontal
    field: the yaw estimate follows it to atan(10 / 21) ~ 25-30 degrees off while the drone holds its
    position; a 1500 A m^2 coil reversing the horizontal field is so far from the filter's heading that
    the gate rejects its heading axis and the yaw holds. (No detector tells the turned heading apart: over
    seeds 1-8 the turned drone raises an alarm in 6, the held one in 3; docs/architecture.md.)"""
    from zuav.runtime.batch import run_batch
    from zuav.scenario import load_scenario

    from pathlib import Path

    scn = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "mag-spoof.toml")
    scn.seed = seed
    summary = run_batch(scn, str(tmp_path), quiet=True, record=True, progress=False)
    ts = np.load(tmp_path / "timeseries.npz")
    t = ts["t"]
    yaw_err = np.degrees(np.abs(np.angle(np.exp(1j * (ts["est_euler"][:, :, 2] - ts["truth_euler"][:, :, 2])))))
    before, late = (t >= 10.0) & (t < 20.0), t >= 40.0
    turned, held = {v["id"]: v for v in summary["vehicles"]}[1], {v["id"]: v for v in summary["vehicles"]}[2]
    assert yaw_err[before].max() < 5.0
    assert 20.0 < yaw_err[late, 0].mean() < 35.0, yaw_err[late, 0].mean()
    assert {a["attacker"] for a in turned["attacks"]} == {"coil-east"} and turned["max_deviation_m"] < 2.0
    # the reversed field does not turn the estimate: it drifts on the gyros alone (a few degrees in 40 s)
    assert yaw_err[t >= 20.0, 1].max() < 10.0 and yaw_err[late, 1].mean() < 0.4 * yaw_err[late, 0].mean()
    j = list(ts["innovation_names"]).index("mag_y")
    assert np.mean(ts["test_ratio"][t >= 21.0, 1, j] > 1.0) > 0.9  # its heading axis gated out
    assert {a["attacker"] for a in held["attacks"]} == {"coil-reversed"} and held["max_deviation_m"] < 1.0


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_lidar_spoofers_phantom_stops_a_drone_short_of_its_goal_and_blanking_makes_another_detour_late(seed):
    """scenarios/lidar-spoof.toml: false returns standing 5 m short of drone 1's goal keep its avoidance from
    ever letting it arrive; blanking the mast ahead of drone 2 from the ground works only while the
    spoofer is in the drone's tilted scan plane, so it detours late rather than hitting the mast. Without
    the spoofers both arrive."""
    from pathlib import Path

    from zuav.runtime.batch import run_batch
    from zuav.scenario import load_scenario

    path = Path(__file__).resolve().parents[1] / "scenarios" / "lidar-spoof.toml"
    out = {}
    for attacked in (True, False):
        scn = load_scenario(path)
        scn.seed = seed
        if not attacked:
            scn.attackers = []
        out[attacked] = {v["id"]: v for v in run_batch(scn, None, quiet=True, record=False)["vehicles"]}
    for v in out[False].values():
        assert v["mission_complete"] and not v["crashed"], v
    phantom, blinded = out[True][1], out[True][2]
    assert not phantom["mission_complete"] and phantom["waypoints_reached"] == 1 and not phantom["crashed"]
    assert {a["attacker"] for a in phantom["attacks"]} == {"phantom"}
    assert blinded["mission_complete"] and not blinded["crashed"] and blinded["max_deviation_m"] > 5.0
    assert {a["attacker"] for a in blinded["attacks"]} == {"blind"}


def test_the_spoofers_returns_stand_where_it_puts_them_and_only_from_its_scan_plane():
    """The lidar model alone: a level scanner 30 m from an injecting spoofer with a 20 m stand-off reads
    10 m in the spoofer's bins only; a removal spoofer blanks a true return; out of the scan plane
    (above 5 degrees of elevation) neither reaches the receiver."""
    from zuav.runtime.stack import VehicleStack
    from zuav.scenario import parse_scenario

    text = ("name = 'l'\nduration_s = 1.0\n[[vehicles]]\nid = 1\nstart = [0.0, 0.0, 0.0]\nlidar = true\n"
            "[[obstacles]]\nshape = 'cylinder'\ncenter = [-8.0, 0.0]\nradius_m = 0.5\nheight_m = 30.0\n")
    st = VehicleStack(parse_scenario(text, "l.toml"))
    st.state[0, 0:3] = [0.0, 0.0, 10.0]
    st.state[0, 3:6] = 0.0
    st.rot[:] = np.eye(3)
    angles = st.lidar.params.bin_angles()
    east, west = int(np.argmin(np.abs(angles))), int(np.argmin(np.abs(np.abs(angles) - np.pi)))

    def scan(*emissions):
        eff = effects_at(list(emissions), st.state[:, 0:3], None, st.ids)
        return st.sensors["lidar"].measure(st.truth(), eff).ranges_m[0]

    clean = scan()
    assert np.isinf(clean[east]) and clean[west] == pytest.approx(7.5, abs=0.2)  # the mast, west
    inject = Emission("s", "optical", "lidar-spoof", (30.0, 0.0, 10.0), standoff_m=20.0, width_deg=8.0)
    got = scan(inject)
    assert got[east] == pytest.approx(10.0, abs=0.2)
    assert np.isfinite(got).sum() == np.isfinite(clean).sum() + 2  # the 8 degrees: the two bins around east
    remove = Emission("s", "optical", "lidar-spoof", (-20.0, 0.0, 10.0), lidar_mode="remove", width_deg=8.0)
    assert np.isinf(scan(remove)[west])
    high = Emission("s", "optical", "lidar-spoof", (30.0, 0.0, 14.0), standoff_m=20.0)  # 7.6 degrees up
    assert np.isinf(scan(high)[east])
    far = Emission("s", "optical", "lidar-spoof", (40.0, 0.0, 10.0), standoff_m=20.0, reach_m=30.0)
    assert np.isinf(scan(far)[east])


def test_a_power_controlled_spoofer_keeps_the_c_n0_monitor_silent_and_drags_the_drone_as_far():
    """The covert drag-off (scenarios/gnss-spoof-covert.toml, its first 60 s) with its fixed EIRP lifts C/N0
    as the drone is dragged toward the spoofer (12.9 dB by 120 s), and the C/N0 monitor fires at 41 s. With power control at a 2-dB
    margin (Humphreys et al.'s receiver-spoofer) the counterfeit stays 2 dB over the sky at the drone, under
    the monitor's threshold, and the drag is the same; the innovation-based CUSUM and GNSS/IMU still see it
    (the counterfeit's velocity is not consistent)."""
    from pathlib import Path

    from zuav.runtime.batch import run_batch
    from zuav.scenario import detector_params, load_scenario

    out = {}
    for margin in (None, 2.0):
        scn = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "gnss-spoof-covert.toml")
        scn.attackers[0].power_margin_db = margin
        scn.duration_s = 60.0
        out[margin] = run_batch(scn, None, progress=False, quiet=True, record=False)["vehicles"][0]
    threshold = detector_params(scn.detectors).cn0_rise_db
    fixed, held = out[None], out[2.0]
    assert fixed["detector_stats"]["cn0_rise"]["max"] > threshold and "cn0" in {a["detector"] for a in fixed["alarms"]}
    assert held["detector_stats"]["cn0_rise"]["max"] <= 2.0 + 0.05 < threshold
    assert "cn0" not in {a["detector"] for a in held["alarms"]}
    assert abs(held["max_deviation_m"] - fixed["max_deviation_m"]) < 1.0 and held["max_deviation_m"] > 10.0
    assert {"cusum", "gnss_imu"} <= {a["detector"] for a in held["alarms"]}


def test_a_rangefinder_relay_under_a_drone_sinks_it_and_one_beside_it_is_untouched(tmp_path):
    """scenarios/range-spoof.toml: the relay's 2-m delay, grown at 0.1 m/s under the range gate, is fused as
    height; drone 1 holds what it believes is 3 m at ~1 m, its estimate never leaving 3 m. Drone 2, 6 m
    away, is within the spoofer's reach but its field of view's footprint is not on the lit disc: it holds.
    The windowed NIS and the barometer-GNSS check catch drone 1. Separate processes fly it bit for bit as
    the batch runtime does (the offset travels in the optical emission message)."""
    from pathlib import Path

    from conftest import assert_truth_equals_batch, zuav_run
    from zuav.runtime.batch import run_batch
    from zuav.scenario import load_scenario

    path = Path(__file__).resolve().parents[1] / "scenarios" / "range-spoof.toml"
    summary = run_batch(load_scenario(path), tmp_path / "b", progress=False, quiet=True)
    ts = np.load(tmp_path / "b" / "timeseries.npz")
    late = ts["t"] >= 45.0
    assert np.all(ts["truth_pos"][late, 0, 2] < 1.3) and np.all(np.abs(ts["est_pos"][late, 0, 2] - 3.0) < 0.2)
    assert np.all(np.abs(ts["truth_pos"][late, 1, 2] - 3.0) < 0.15)
    one, two = summary["vehicles"]
    assert {"nis_window", "baro_gnss"} <= {a["detector"] for a in one["alarms"]}
    assert not two["alarms"]
    # separate processes, cut to 32 s (past the onset and 1.2 m of the relay's growth), against a batch run of the same
    cut = tmp_path / "cut.toml"
    cut.write_text(path.read_text().replace("duration_s = 60.0", "duration_s = 32.0"))
    run_batch(load_scenario(cut), tmp_path / "bc", progress=False, quiet=True)
    res = zuav_run(str(cut), "--out", str(tmp_path / "d"))
    assert res.returncode in (0, 1), res.stdout[-2000:] + res.stderr[-2000:]
    assert assert_truth_equals_batch(tmp_path / "d" / "run.mcap", np.load(tmp_path / "bc" / "timeseries.npz"),
                                     "range-spoof") >= 32 * 5 - 1


def test_a_patch_antenna_sees_a_ground_jammer_through_its_horizon_and_back_lobes():
    import math

    from zuav.models.propagation import PATCH_BACK_DBI, PATCH_HORIZON_DBI, PATCH_ZENITH_DBI, patch_gain_dbi

    g = patch_gain_dbi(np.radians([0.0, 90.0, 120.0, 180.0]))
    assert g.tolist() == pytest.approx([PATCH_ZENITH_DBI, PATCH_HORIZON_DBI, PATCH_BACK_DBI, PATCH_BACK_DBI])
    assert np.all(np.diff(patch_gain_dbi(np.linspace(0.0, math.pi, 50))) <= 1e-12)  # never rises away from zenith
    # a 10 mW jammer on the ground 1 km away: a drone at 10 m with a patch keeps its fix where the isotropic
    # antenna loses it (1.63 km): the jammer is 0.5 degrees below its horizon, -7.1 dBi, which brings the
    # fix-loss distance in to ~0.72 km
    e = Emission("j", "rf", "noise_jammer", (0.0, 0.0, 2.0), eirp_dbm=10.0, waveform_q=2.0)
    text = ("name = 'rx'\nduration_s = 1.0\n[sensors]\ngnss_antenna = '{a}'\n[[vehicles]]\nid = 1\n"
            "start = [1000.0, 0.0, 0.0]\n")
    got = {}
    for antenna in ("isotropic", "patch"):
        st = VehicleStack(parse_scenario(text.format(a=antenna), "rx.toml"))
        st.state[:, 2] = 10.0
        from zuav.runtime.world import rf_channel_of

        eff = effects_at([e], st.state[:, 0:3], None, st.ids, rf=rf_channel_of(st.scenario))
        got[antenna] = st.gnss.measure(st.truth(), eff).fix_type[0] == 3
    assert got == {"isotropic": False, "patch": True}


def test_two_ray_propagation_falls_as_the_fourth_power_beyond_its_break_distance_and_ripples_inside():
    """Rappaport's two-ray model (Gamma = -1): inside the break distance 4 h_t h_r / lambda the direct and
    reflected rays interfere (between free space -inf and +6 dB); far beyond it the power falls 40 dB per
    decade. A patch does not separate the two rays of a distant ground emitter (both arrive near its horizon):
    the same fall, its horizon gain lower."""
    from zuav.models.propagation import GPS_L1_HZ, SPEED_OF_LIGHT, RfChannel, received_power_dbm

    e = Emission("j", "rf", "noise_jammer", (0.0, 0.0, 2.0), eirp_dbm=10.0, waveform_q=2.0)
    lam = SPEED_OF_LIGHT / GPS_L1_HZ
    h_r = 10.0
    brk = 4 * 2.0 * h_r / lam

    def power(d, rf):
        d = np.atleast_1d(np.asarray(d, float))
        return received_power_dbm(e, np.stack([d, 0 * d, h_r + 0 * d], axis=1), rf=rf)

    free, two = RfChannel(), RfChannel(propagation="two-ray")
    far = power([20 * brk, 200 * brk], two)
    assert far[0] - far[1] == pytest.approx(40.0, abs=0.5)
    near = np.linspace(20.0, 0.5 * brk, 400)
    ripple = power(near, two) - power(near, free)
    assert ripple.max() == pytest.approx(6.0, abs=0.3) and ripple.min() < -10.0
    patched = power([20 * brk, 200 * brk], RfChannel("patch", "two-ray"))
    assert patched[0] - patched[1] == pytest.approx(40.0, abs=0.5)
    assert patched - far == pytest.approx([-7.0, -7.0], abs=0.3)


def _spoofed_epochs(power_dbm: float, seconds: float = 3.0, sky_offset_m: float = 30.0):
    """A parked receiver under a counterfeit of power_dbm at the antenna from t = 0: per 10-Hz epoch,
    (t, fix_type, solution follows the counterfeit, channels reporting the counterfeit's C/N0)."""
    from zuav.models.effects import Effects

    st = VehicleStack(parse_scenario("name = 'rx'\nduration_s = 1.0\n[sensors]\ngnss_capture = 'per-satellite'\n"
                                     "[[vehicles]]\nid = 1\nstart = [0.0, 0.0, 0.0]\n", "rx.toml"))
    rx = st.gnss
    eff = Effects.none(1)
    eff.gnss_spoof_power_dbm[:] = power_dbm
    eff.gnss_spoof_pos_offset_enu[:] = [sky_offset_m, 0.0, 0.0]
    out = []
    for k in range(int(seconds * 10)):
        truth = st.truth()
        truth.t = 0.1 * k
        f = rx.measure(truth, eff)
        counterfeit_cn0 = power_dbm - rx.params.noise_density_dbm_hz
        out.append((truth.t, int(f.fix_type[0]), bool(f.spoofed[0]), int(np.sum(np.isclose(f.cn0_dbhz[0], counterfeit_cn0)))))
    return rx, out


def test_per_satellite_capture_is_judged_against_each_satellites_own_power():
    """[sensors] gnss_capture = "per-satellite". zuav's sky arrives at -123.8 dBm (zenith) to -134.8 dBm. A counterfeit 2.4 dB weaker than the strongest
    (-126.2 dBm) takes the 8 channels it exceeds, a majority: the solution is the counterfeit's, and the four
    stronger satellites keep their own C/N0 (it used to take all twelve). At -130 dBm it takes 5 of 12, a
    minority: the receiver drops them and stays on the authentic solution with the other 7."""
    from zuav.models.sensors.gnss import capture_power_dbm

    rx, strong = _spoofed_epochs(float(rx_power_strongest()) - 2.4)
    assert strong[-1][2] and strong[-1][3] == 8 and strong[-1][1] == 3
    _, weak = _spoofed_epochs(-130.0)
    assert not any(spoofed for _, _, spoofed, _ in weak) and all(fix == 3 for _, fix, _, _ in weak)
    assert weak[-1][3] == 5
    assert capture_power_dbm(rx.params) == pytest.approx(np.sort(rx.sat_power_dbm)[6])  # 7 of 12: -129.4 dBm
    assert capture_power_dbm() == pytest.approx(-128.5)  # the default rule: the IS-GPS-200 minimum


def rx_power_strongest() -> float:
    from zuav.models.sensors.gnss import GnssParams, nominal_cn0_dbhz

    p = GnssParams()
    return float(np.max(nominal_cn0_dbhz(p)) + p.noise_density_dbm_hz)


def test_with_per_satellite_capture_the_loops_lose_lock_for_a_second_at_capture():
    """Tractor Beam's brief error at onset: for capture_transient_s the captured channels are out of the
    solution. A counterfeit stronger than every satellite leaves none, so there is no fix for a second;
    one that takes 8 of 12 leaves 4, an authentic fix, for that second; then the counterfeit's solution."""
    _, full = _spoofed_epochs(-118.0)
    first = [(t, fix, spoofed) for t, fix, spoofed, _ in full if t < 1.0 - 1e-9]
    assert all(fix == 0 and not spoofed for _, fix, spoofed in first)
    assert all(fix == 3 and spoofed for t, fix, spoofed, _ in full if t >= 1.0 - 1e-9)
    _, part = _spoofed_epochs(rx_power_strongest() - 2.4)
    assert all(fix == 3 and not spoofed for t, fix, spoofed, _ in part if t < 1.0 - 1e-9)
    assert all(spoofed for t, fix, spoofed, _ in part if t >= 1.0 - 1e-9)


@pytest.mark.parametrize("capture", ["minimum-power", "per-satellite"])
def test_the_spoofers_drawn_radius_is_where_it_takes_the_receivers_solution(capture):
    """The sphere a recording draws round a spoofer is where the scenario's receivers report the counterfeit's
    solution, under either capture rule (1 % inside: taken, once the loss of lock at capture is over; 1 %
    outside: not); the attackers' power control aims at the same power."""
    from zuav.attacks.attackers import scenario_capture_power_dbm
    from zuav.runtime.world import rf_channel_of

    e = Emission("s", "rf", "gnss_spoofer", (0.0, 0.0, 0.0), eirp_dbm=-50.0, spoof_pos_offset_enu=(30.0, 0.0, 0.0))
    r = effect_radius_m(e, capture=capture)
    text = (f"name = 'rx'\nduration_s = 1.0\n[sensors]\ngnss_capture = '{capture}'\n"
            f"[[vehicles]]\nid = 1\nstart = [{0.99 * r}, 0.0, 0.0]\n[[vehicles]]\nid = 2\nstart = [{1.01 * r}, 0.0, 0.0]\n")
    st = VehicleStack(parse_scenario(text, "rx.toml"))
    rf = rf_channel_of(st.scenario)
    assert rf.capture_power_dbm == pytest.approx(scenario_capture_power_dbm(st.scenario))
    eff = effects_at([e], st.state[:, 0:3], None, st.ids, rf=rf)
    (name, kind, reached), = eff.sources
    assert name == "s" and reached.tolist() == [True, False]  # what it reached is what it takes
    for k in range(15):
        truth = st.truth()
        truth.t = 0.1 * k
        fix = st.gnss.measure(truth, eff)
    assert fix.spoofed.tolist() == [True, False]

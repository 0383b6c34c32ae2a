"""Attacks (issue 8): the physics against the reference's numbers, the shipped attack scenarios' outcomes
from their summary.json, batch == distributed, and attacker configurations refused by field."""

import json
from pathlib import Path

import numpy as np
import pytest

from zuav.attacks.activation import Activation, inside_region
from zuav.models.propagation import jamming_radius_m
from zuav.models.sensors.gnss import effective_cn0_dbhz
from zuav.runtime.batch import run_batch
from zuav.scenario import Activation as ActivationSpec
from zuav.scenario import Region, ScenarioError, load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"


# -- physics ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("eirp, gain, expected_m", [
    (0.0, 0.0, 716.0), (0.0, -5.0, 403.0), (0.0, -10.0, 227.0), (10.0, 0.0, 2300.0), (20.0, -5.0, 4000.0),
    (30.0, 0.0, 22700.0), (40.0, -10.0, 22700.0),
])
def test_jamming_radius_matches_the_reference_table(eirp, gain, expected_m):
    # attacks-remoteid.md §1.4: free space, J/S_max = 35 dB, S = -128.5 dBm
    assert jamming_radius_m(eirp, gain, 35.0) == pytest.approx(expected_m, rel=0.02)


@pytest.mark.parametrize("q, js_track, js_acq", [(1.0, 32.0, 26.8), (1.5, 33.8, 28.6), (2.0, 35.0, 29.8)])
def test_tracking_and_reacquisition_thresholds_from_effective_cn0(q, js_track, js_acq):
    # C/N0 = 45 dB-Hz; J/N0 = J/S + C/N0 (both relative to the same authentic power)
    assert effective_cn0_dbhz(np.array(45.0), 45.0 + js_track, q) == pytest.approx(28.0, abs=0.1)
    assert effective_cn0_dbhz(np.array(45.0), 45.0 + js_acq, q) == pytest.approx(33.0, abs=0.1)


def test_regions_circles_and_polygons():
    circle = Region(center=[10.0, 0.0], radius_m=5.0, max_alt_m=50.0)
    pts = np.array([[10.0, 4.0, 1.0], [10.0, 6.0, 1.0], [10.0, 0.0, 60.0]])
    assert inside_region(circle, pts).tolist() == [True, False, False]
    square = Region(polygon=[[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]])
    pts = np.array([[5.0, 5.0, 0.0], [11.0, 5.0, 0.0], [-0.1, 5.0, 0.0], [9.9, 9.9, 0.0]])
    assert inside_region(square, pts).tolist() == [True, False, False, True]


def test_activation_combines_conditions_and_duty_cycles():
    none = np.zeros((0, 3))
    both = Activation(ActivationSpec(windows=[[10.0, 20.0]], within_m=5.0))
    near, far = np.array([[1.0, 0.0, 0.0]]), np.array([[50.0, 0.0, 0.0]])
    own = np.zeros(3)
    assert both.evaluate(15.0, own, near) and not both.evaluate(15.0, own, far) and not both.evaluate(25.0, own, near)
    either = Activation(ActivationSpec(windows=[[10.0, 20.0]], within_m=5.0, combine="any"))
    assert either.evaluate(25.0, own, near) and either.evaluate(15.0, own, far) and not either.evaluate(25.0, own, far)
    duty = Activation(ActivationSpec(duty_period_s=2.0, duty_on_s=0.5))
    assert [duty.evaluate(t, own, none) for t in (0.0, 0.4, 0.6, 2.2, 3.9)] == [True, True, False, True, False]
    user = Activation(ActivationSpec(user=True, script=[[5.0, 1], [8.0, 0]]))
    assert [user.evaluate(t, own, none) for t in (0.0, 5.0, 7.9, 8.0)] == [False, True, True, False]
    user.set_user(True)
    assert user.evaluate(9.0, own, none)


# -- the shipped scenarios ----------------------------------------------------------------------------
def _run(name: str, tmp_path: Path, seed: int | None = None) -> tuple[dict, dict]:
    scn = load_scenario(SCENARIOS / f"{name}.toml")
    if seed is not None:
        scn.seed = seed
    summary = run_batch(scn, tmp_path, progress=False, quiet=True)
    series = dict(np.load(tmp_path / "timeseries.npz"))
    return summary, series


def _alarm(v: dict, detector: str) -> float | None:
    return next((a["t_s"] for a in v["alarms"] if a["detector"] == detector), None)


@pytest.mark.parametrize("seed", [None, 1, 2])
def test_overt_spoofing_is_rejected_by_the_gate_then_accepted_after_the_7_s_reset(tmp_path, seed):
    summary, series = _run("gnss-spoof-overt", tmp_path, seed)
    v = summary["vehicles"][0]
    assert [a["attacker"] for a in v["attacks"]] == ["spoofer"] and v["attacks"][0]["start_s"] == pytest.approx(20.0, abs=0.1)
    gate, reset = _alarm(v, "ekf_gate"), _alarm(v, "ekf_reset")
    assert gate == pytest.approx(20.1, abs=0.3)
    assert reset - gate == pytest.approx(7.0, abs=0.3)  # EKF2 reset_timeout_max
    assert v["gnss_pos_resets"] == 1
    # displaced opposite to the 30 m east offset
    t = series["t"]
    before, after = series["truth_pos"][t < reset - 0.5][-1, 0, 0], series["truth_pos"][-1, 0, 0]
    assert abs(before) < 1.0 and after == pytest.approx(-30.0, abs=2.0)
    assert v["final_deviation_m"] == pytest.approx(30.0, abs=2.0) and v["max_deviation_before_detection_m"] < 0.5


@pytest.mark.parametrize("seed", [None, 1, 2, 3])  # the file's seed and three more: not one lucky draw
def test_covert_drag_off_moves_the_drone_opposite_without_a_gate_alarm_and_cusum_catches_it(tmp_path, seed):
    summary, series = _run("gnss-spoof-covert", tmp_path, seed)
    v = summary["vehicles"][0]
    assert _alarm(v, "ekf_gate") is None and _alarm(v, "ekf_reset") is None
    cusum = _alarm(v, "cusum")
    assert cusum is not None and 30.0 < cusum < 60.0
    assert v["time_to_detect_s"] is not None
    x = series["truth_pos"][:, 0, 0]
    assert x[-1] < -35.0  # dragged west by a spoofed offset toward east (40 m at most)
    est = series["est_pos"][:, 0, 0]
    assert abs(est[-1]) < 2.0  # while the drone believes it holds its position
    assert v["max_deviation_before_detection_m"] < 5.0 < v["final_deviation_m"]


def test_gnss_jamming_four_activation_strategies(tmp_path):
    summary, _ = _run("gnss-jamming", tmp_path)
    by_id = {v["id"]: v for v in summary["vehicles"]}
    expect = {1: "user", 2: "place", 3: "time", 4: "combined"}
    for vid, attacker in expect.items():
        v = by_id[vid]
        assert {a["attacker"] for a in v["attacks"]} == {attacker}, vid  # only its own jammer reaches it
        assert _alarm(v, "jamming") is not None and v["time_to_detect_s"] is not None and v["time_to_detect_s"] < 1.0
        kinds = [f["kind"] for f in v["failsafe"]]
        assert kinds[:2] == ["failsafe", "failsafe_action"], vid  # position lost: hold, then land (PX4)
        assert v["landed"] and not v["crashed"]
    user = by_id[1]["attacks"][0]
    assert (user["start_s"], user["end_s"]) == pytest.approx((30.0, 45.0), abs=0.1)  # the user's script
    timed = by_id[3]["attacks"][0]
    assert (timed["start_s"], timed["end_s"]) == pytest.approx((40.0, 55.0), abs=0.1)
    assert by_id[2]["attacks"][0]["start_s"] > 10.0  # only once its drone is inside the region
    assert by_id[4]["attacks"][0]["start_s"] >= 20.0  # window and range


def test_swarm_spoofing_per_victim_keeps_the_formation_one_transmitter_collapses_the_estimates(tmp_path):
    summary, series = _run("swarm-spoof", tmp_path)
    t, truth, est = series["t"], series["truth_pos"][:, :, 0:2], series["est_pos"][:, :, 0:2]
    start = truth[np.searchsorted(t, 19.0)]
    # per-victim offsets ramped to 10 m north (20-60 s): every drone shifted 10 m south, formation kept
    shift = truth[np.searchsorted(t, 59.0)] - start
    assert np.allclose(shift, [0.0, -10.0], atol=1.0), shift
    # one transmitter (80 s on): after the gate's 7 s every receiver reports the same position
    collapsed = est[np.searchsorted(t, 88.0)]
    assert np.ptp(collapsed, axis=0).max() < 1.0 and np.ptp(start, axis=0).min() > 19.0
    by_id = {v["id"]: v for v in summary["vehicles"]}
    assert by_id[1]["final_deviation_m"] == pytest.approx(30.0, abs=2.0)  # the lead: displaced by the offset
    assert all(by_id[i]["max_deviation_m"] > 50.0 for i in (2, 3, 4))  # the others chase a point that stays put
    for v in summary["vehicles"]:
        assert [a["attacker"] for a in v["attacks"]] == ["inject", "tx"]
        assert _alarm(v, "ekf_reset") is not None


def test_acoustic_injection_at_resonance_downs_the_drone_and_off_resonance_does_nothing(tmp_path):
    summary, series = _run("imu-acoustic", tmp_path)
    by_id = {v["id"]: v for v in summary["vehicles"]}
    hit, spared = by_id[1], by_id[2]
    assert {a["attacker"] for a in hit["attacks"]} == {"resonant"}  # each drone reached by its own speaker only
    assert {a["attacker"] for a in spared["attacks"]} == {"detuned"}
    t = series["t"]
    att_err = np.degrees(np.abs(series["truth_euler"][:, :, 0:2] - series["est_euler"][:, :, 0:2])).max(axis=2)
    assert att_err[t >= 20.0, 0].max() > 10.0 and att_err[t >= 20.0, 1].max() < 3.0
    # the hit drone's estimate runs away and the gate rejects GNSS; 124 dB at the gyro (calibrated to the
    # 40 m range of a 140 dB source, tests/test_acoustic_range.py) is a 12 rad/s tone: it falls within 5 s
    # of the tone's start, before EKF2_NOAID_TOUT could land it (with the gyro 4.9 times less sensitive,
    # before issue #19, the failsafe landed it far off its path)
    assert hit["alarms"] and hit["max_deviation_m"] > 20.0
    assert hit["crashed"] and hit["crash"]["cause"] == "ground_impact" and 20.0 < hit["crash"]["t_s"] < 25.0
    assert not spared["crashed"] and spared["alarms"] == [] and spared["max_deviation_m"] < 0.1
    voted = by_id[3]  # two IMUs of different makes, the same resonant tone beside it: the vote saves it
    assert not voted["crashed"] and voted["max_deviation_m"] < 10.0
    assert _alarm(voted, "imu_vote") == pytest.approx(20.05, abs=0.05)
    events = [json.loads(x) for x in (tmp_path / "events.jsonl").read_text().splitlines()]
    switches = [e for e in events if e["kind"] == "imu_switch"]
    assert [(e["vehicle"], e["detail"][:8]) for e in switches] == [(3, "to IMU 2")]


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_two_imus_in_clean_flight_never_vote(seed):
    scn = parse_scenario(f"""
name = "two-imus"
duration_s = 60.0
seed = {seed}
[[vehicles]]
id = 1
start = [0.0, 0.0, 0.0]
redundant_imu = true
mission = [[20.0, 0.0, 10.0], [20.0, 20.0, 12.0]]
""", "two-imus.toml")
    summary = run_batch(scn, None, progress=False, quiet=True)
    v = summary["vehicles"][0]
    assert v["alarms"] == [] and v["mission_complete"], v


def test_flow_spoofing_drone_follows_the_pattern(tmp_path):
    summary, series = _run("flow-spoof", tmp_path)
    t, truth, est = series["t"], series["truth_pos"][:, 0], series["est_pos"][:, 0]
    at = lambda s: np.searchsorted(t, s)  # noqa: E731
    moved = truth[at(45.0), 0] - truth[at(25.0), 0]
    assert moved == pytest.approx(0.3 * 20.0, abs=1.0)  # the pattern's 0.3 m/s east
    assert abs(truth[at(45.0), 1] - truth[at(25.0), 1]) < 0.5
    assert abs(est[at(45.0), 0]) < 0.5  # while the drone believes it holds still
    v = summary["vehicles"][0]
    assert v["attacks"][0]["attacker"] == "projector" and v["final_deviation_m"] > 9.0


@pytest.mark.parametrize("seed", [1, 2])
def test_a_consistent_drag_off_under_the_stealth_cap_evades_the_innovation_tests_and_above_it_gnss_imu_catches_it(seed):
    """With spoofed velocity consistent with the offset, only the offset's acceleration disagrees with the
    IMU: at 0.05 m/s^2 (<< EKF2_ABL_LIM) no innovation test fires; at 0.5 m/s^2 the GNSS-IMU test does."""
    results = {}
    for accel in (0.05, 0.5):
        scn = load_scenario(SCENARIOS / "gnss-spoof-covert.toml")
        scn.seed = seed
        a = scn.attackers[0]
        a.consistent_velocity, a.accel_m_s2, a.speed_m_s = True, accel, 2.0
        v = run_batch(scn, None, progress=False, quiet=True)["vehicles"][0]
        results[accel] = v
        assert v["final_deviation_m"] > 35.0  # dragged either way
    quiet = {a["detector"] for a in results[0.05]["alarms"]}
    assert not quiet & {"ekf_gate", "ekf_reset", "nis_window", "cusum", "gnss_imu"}, quiet
    assert _alarm(results[0.5], "gnss_imu") is not None and _alarm(results[0.5], "gnss_imu") < 35.0


def test_flow_spoofing_with_gnss_healthy_is_caught_by_the_gnss_flow_check():
    scn = load_scenario(SCENARIOS / "flow-spoof.toml")
    scn.faults = []  # GNSS stays: the filter fuses both, and flow disagrees with GNSS
    v = run_batch(scn, None, progress=False, quiet=True)["vehicles"][0]
    found = _alarm(v, "gnss_flow")
    assert found is not None and 25.0 < found < 35.0
    assert v["max_deviation_m"] < 3.0


def test_nominal_runs_raise_no_alarms(tmp_path):
    """Detectors on clean runs: the demo's four drones over three seeds raise nothing."""
    scn = load_scenario(ROOT / "zuav" / "data" / "demo.toml")
    for seed in (1, 2, 3):
        scn.seed = seed
        summary = run_batch(scn, None, progress=False, quiet=True)
        assert all(v["alarms"] == [] for v in summary["vehicles"]), seed


# cut to this many seconds for the distributed-vs-batch comparison: past every attack's onset and every
# kind of alarm the whole scenario raises (gnss-jamming's last jammer at 40 s and its landing at 50 s, the
# covert drag-off at 30 s, the acoustic injection and its alarms from 20 s, the projected pattern at 25 s);
# swarm-spoof's two phases are moved closer (the per-victim one 20-40 s, the transmitter from 50 s), which
# at 62 s raises every alarm kind the 130-s story does
SHORTENED = {"swarm-spoof": 62.0, "gnss-jamming": 60.0, "gnss-spoof-covert": 60.0, "imu-acoustic": 35.0,
             "flow-spoof": 45.0, "lidar-spoof": 50.0}
MOVED = {"swarm-spoof": (("windows = [[80.0, 130.0]]", "windows = [[50.0, 130.0]]"),
                         ("windows = [[20.0, 60.0]]", "windows = [[20.0, 40.0]]"))}
ATTACK_SCENARIOS = ("gnss-spoof-overt", "gnss-spoof-covert", "gnss-jamming", "swarm-spoof", "imu-acoustic", "flow-spoof",
                    "mag-spoof", "lidar-spoof")


def _batch_and_distributed(name: str, tmp_path: Path) -> tuple[dict, dict]:
    from conftest import zuav_run

    path = SCENARIOS / f"{name}.toml"
    if name in SHORTENED:  # the comparison needs every attack's onset, not the whole story: keep CI short
        import re

        text = re.sub(r"(?m)^duration_s = .*$", f"duration_s = {SHORTENED[name]:.1f}", path.read_text(), count=1)
        for before, after in MOVED.get(name, ()):
            assert before in text, (name, before)
            text = text.replace(before, after)
        path = tmp_path / f"{name}.toml"
        path.write_text(text)
    batch = run_batch(load_scenario(path), tmp_path / "b", progress=False, quiet=True)
    proc = zuav_run(str(path), "--out", str(tmp_path / "d"), "--no-progress", timeout=400)
    assert proc.returncode in (0, 1), proc.stdout + proc.stderr  # 1: missions cut short by the attack
    dist = json.loads((tmp_path / "d" / "summary.json").read_text())
    assert "failure" not in dist, dist
    return batch, dist


@pytest.mark.parametrize("name", [n for n in ATTACK_SCENARIOS if n != "gnss-spoof-overt"])
def test_every_attack_scenario_gives_the_same_summary_distributed_and_batch(name, tmp_path):
    batch, dist = _batch_and_distributed(name, tmp_path)
    assert len(dist["vehicles"]) == len(batch["vehicles"])
    for b, d in zip(batch["vehicles"], dist["vehicles"]):
        for key, value in b.items():
            assert d[key] == value, (b["id"], key)


def test_batch_and_distributed_agree_under_attack(tmp_path):
    batch, dist = _batch_and_distributed("gnss-spoof-overt", tmp_path)
    b, d = batch["vehicles"][0], dist["vehicles"][0]
    for key, value in b.items():
        assert d[key] == value, key
    # the recording shows the attack: the spoofer drawn with its capture sphere, its start and the alarms
    from mcap.reader import make_reader

    from zuav.models.propagation import SPOOF_CAPTURE_RATIO_DB, jamming_radius_m

    scenes, events = [], []
    with open(tmp_path / "d" / "run.mcap", "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            if channel.topic.endswith("/air/rf/spoofer/foxglove/scene"):
                scenes.append((message.log_time, json.loads(message.data)))
            elif "/event/" in channel.topic:
                events.append(json.loads(message.data))
    assert scenes, "no scene entity for the spoofer"
    first = scenes[0][1]["entities"][0]
    radius = jamming_radius_m(-48.0, 0.0, SPOOF_CAPTURE_RATIO_DB)  # the scenario's EIRP, capture at eta = 1
    assert first["id"] == "emitter/spoofer" and first["spheres"][0]["size"]["x"] == pytest.approx(2 * radius)
    assert scenes[0][0] == pytest.approx(20e9, abs=1e8)  # drawn when it switches on
    kinds = [(e["source"], e["kind"]) for e in events]
    assert ("attacker/spoofer", "attack_start") in kinds and ("uav/1", "alarm") in kinds
    # zuav report on both directories: one PNG per vehicle and the metrics table
    from zuav.cli import main

    for run_dir in (tmp_path / "b", tmp_path / "d"):
        assert main(["report", str(run_dir)]) == 0
        png = run_dir / "report-uav1.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    # the distributed report has the detector panel too: each statistic read from the recording crosses its
    # threshold when the batch time series' does (within its 0.1-s log period: the bus carries every step)
    from zuav.report import _series_from_recording

    ts = dict(np.load(tmp_path / "b" / "timeseries.npz"))
    rec = _series_from_recording(tmp_path / "d" / "run.mcap", [1])
    assert list(rec["statistic_names"]) == list(ts["statistic_names"])
    assert np.array_equal(rec["statistic_thresholds"], ts["statistic_thresholds"])
    crossed = 0
    for c, name in enumerate(ts["statistic_names"]):
        th = ts["statistic_thresholds"][c]
        over_b = np.flatnonzero(np.nan_to_num(ts["detector_stats"][:, 0, c], nan=-np.inf) > th)
        over_d = np.flatnonzero(np.nan_to_num(rec["detector_stats"][:, 0, c], nan=-np.inf) > th)
        assert bool(over_b.size) == bool(over_d.size), name
        if over_b.size:
            crossed += 1
            assert abs(ts["t"][over_b[0]] - rec["t"][over_d[0]]) <= 0.1 + 1e-9, name
    assert crossed >= 2


def test_report_of_a_directory_without_a_run_says_what_is_missing(tmp_path, capsys):
    from zuav.cli import main

    assert main(["report", str(tmp_path)]) == 2
    assert "summary.json" in capsys.readouterr().err


# -- configurations refused by field -----------------------------------------------------------------
BASE = """
name = "bad"
duration_s = 10.0
[[vehicles]]
id = 1
start = [0.0, 0.0, 0.0]
[[attackers]]
id = "a"
"""


@pytest.mark.parametrize("body, field", [
    ('kind = "death-ray"', "attackers[0].kind"),
    ('kind = "jammer"\neirp_dbm = 200.0', "attackers[0].eirp_dbm"),
    ('kind = "jammer"\n[attackers.activation]\nregion = { center = [0.0], radius_m = 5.0 }', "attackers[0].activation.region"),
    ('kind = "jammer"\n[attackers.activation]\nregion = { polygon = [[0.0, 0.0], [1.0, 1.0]] }',
     "attackers[0].activation.region.polygon"),
    ('kind = "jammer"\n[attackers.activation]\nwindows = [[5.0, 1.0]]', "attackers[0].activation.windows[0]"),
    ('kind = "gnss-spoof"\nstrategy = "ramp"', "attackers[0].offset_enu"),
    ('kind = "jammer"\ntargets = [7]', "attackers[0].targets"),
    ('kind = "jammer"\npath = [[0.0, 1.0, 2.0]]', "attackers[0].path[0]"),
])
def test_bad_attacker_configuration_names_the_field(body, field):
    with pytest.raises(ScenarioError) as err:
        parse_scenario(BASE + body, "bad.toml")
    assert f"bad.toml: {field}" in str(err.value)


def test_a_killed_attacker_stops_emitting_and_the_run_goes_on(tmp_path):
    """A real world (router, recorder, UAV, jammer and clock processes); the jammer is SIGKILLed mid-run."""
    import os
    import signal
    import subprocess
    import sys
    import threading
    import time

    from conftest import stop_orchestrator
    from procs import ProcessTree, small_scenario, unique_world

    world = unique_world("killjam")
    path = tmp_path / "k.toml"
    small_scenario(path, world, vehicles=1, duration=20.0)
    path.write_text(path.read_text() + '[[attackers]]\nid = "jam"\nkind = "jammer"\npos = [5.0, 0.0, 0.0]\n'
                                       'eirp_dbm = -50.0\n')
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "zuav.cli", "run", str(path), "--out", str(out), "--policy", "drop",
                          "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         env=os.environ | {"PYTHONUNBUFFERED": "1"})
    p.tree = ProcessTree(p.pid)
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(x) for x in p.stdout], daemon=True).start()

    def until(cond, timeout):
        deadline = time.monotonic() + timeout
        while not cond() and time.monotonic() < deadline:
            time.sleep(0.1)
        return cond()

    try:
        assert until(lambda: sum("joined world" in x for x in lines) >= 2, 60), "".join(lines)
        rec = out / "run.mcap"
        assert until(lambda: rec.exists() and rec.stat().st_size > 50_000, 60), "".join(lines)
        jammer = p.tree.find("zuav.agents.jammer --id jam ")
        assert jammer, "".join(lines)
        os.kill(jammer[0], signal.SIGKILL)
        rc = p.wait(120)
    finally:
        stop_orchestrator(p)
    text = "".join(lines)
    assert rc in (0, 1), text
    summary = json.loads((out / "summary.json").read_text())
    assert "failure" not in summary and list(summary["dropped"]) == ["jammer/jam"], summary
    dropped_at = summary["dropped"]["jammer/jam"]
    assert summary["sim_time_s"] == 20.0  # the run went on to its end
    v = summary["vehicles"][0]
    (attack,) = v["attacks"]  # jammed from the start, and no more soon after the jammer died
    assert attack["attacker"] == "jam" and attack["start_s"] < 1.0
    assert attack["end_s"] < min(dropped_at + 2.0, 19.0), (attack, dropped_at)
    assert p.survivors == []


def test_a_fault_on_a_second_imu_the_vehicle_lacks_names_the_field():
    text = ('name = "x"\nduration_s = 5.0\n[[vehicles]]\nid = 1\nstart = [0.0, 0.0, 0.0]\n'
            '[[faults]]\nvehicle = 1\nsensor = "imu2"\nmode = "off"\n')
    with pytest.raises(ScenarioError, match=r"x.toml: faults\[0\].sensor: vehicle 1 has no second IMU"):
        parse_scenario(text, "x.toml")
    parse_scenario(text.replace("start = [0.0, 0.0, 0.0]\n", "start = [0.0, 0.0, 0.0]\nredundant_imu = true\n"), "x.toml")


def test_acoustic_modes_key_the_tone():
    from zuav.attacks.attackers import Attacker
    from zuav.scenario import Attacker as Spec

    keying = {mode: Attacker(Spec(id="s", kind="acoustic", acoustic_mode=mode, swing_asymmetry=0.3), 0, 0.04, [1])
              .emission(0.0, {}).keying for mode in ("dos", "switching", "side-swing")}
    assert keying == {"dos": 1.0, "switching": 0.0, "side-swing": 0.3}


def test_time_only_spoofing_shifts_the_receivers_clock_and_the_time_check_sees_it(tmp_path):
    from zuav.runtime.stack import VehicleStack
    from zuav.runtime.world import BatchWorld

    text = (SCENARIOS / "gnss-spoof-overt.toml").read_text().replace('strategy = "step"', 'strategy = "time"\n'
                                                                     'time_offset_s = 0.5\ntime_drift = 0.001')
    scn = parse_scenario(text, "time.toml")
    st = VehicleStack(scn)
    world = BatchWorld(scn, st)
    offsets = {}

    def observe(stack):
        g = stack.readings.get("gnss")
        if g is not None:
            offsets[round(stack.t, 3)] = float(g.time_s[0] - stack.t)

    while st.t < 40.0:
        world.update(st)
        st.run(st.div_autopilot, observe=observe)
    before = [d for t, d in offsets.items() if t < 19.9]
    after = [(t, d) for t, d in offsets.items() if t > 21.0]
    assert max(map(abs, before)) < 1e-9
    assert all(d == pytest.approx(0.5 + 0.001 * (t - 20.0), abs=0.002) for t, d in after)
    v = run_batch(scn, None, progress=False, quiet=True)["vehicles"][0]
    assert _alarm(v, "gnss_time") == pytest.approx(20.1, abs=0.1)
    assert v["final_deviation_m"] < 0.5  # the position is true: only the clock moved


def test_a_user_switches_a_live_attacker_on_and_off_with_zuav_attack(tmp_path):
    """A real world; `zuav attack jam on`, then `off`, from another process while it runs."""
    import os
    import re
    import subprocess
    import sys
    import threading
    import time

    from conftest import stop_orchestrator, wait_for_recording
    from procs import ProcessTree, small_scenario, unique_world

    world = unique_world("userjam")
    path = tmp_path / "u.toml"
    small_scenario(path, world, vehicles=1, duration=200.0)
    path.write_text(path.read_text() + '[[attackers]]\nid = "jam"\nkind = "jammer"\npos = [5.0, 0.0, 0.0]\n'
                                       'eirp_dbm = -50.0\n[attackers.activation]\nuser = true\n')
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "zuav.cli", "run", str(path), "--out", str(out), "--no-progress"],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         env=os.environ | {"PYTHONUNBUFFERED": "1"})
    p.tree = ProcessTree(p.pid)
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(x) for x in p.stdout], daemon=True).start()

    def router_endpoint() -> str:
        # the router prints its line when its session has opened, which can be after the world has started
        # stepping (it listens before zenoh.open returns): wait for the line, do not assume it is there
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline:
            for x in list(lines):
                if m := re.search(r"listening on (tcp/\S+)", x):
                    return m.group(1)
            time.sleep(0.05)
        raise AssertionError("the router never said where it listens:\n" + "".join(lines))

    def attack(attacker: str, state: str) -> subprocess.CompletedProcess:
        ep = router_endpoint()
        return subprocess.run([sys.executable, "-m", "zuav.cli", "attack", attacker, state, "--world", world,
                               "--connect", ep, "--timeout", "3"], capture_output=True, text=True, timeout=60)

    try:
        wait_for_recording(out, 100_000)
        assert attack("jam", "on").returncode == 0
        wait_for_recording(out, (out / "run.mcap").stat().st_size + 200_000)  # the world steps on, jammed
        assert attack("jam", "off").returncode == 0
        missing = attack("nobody", "on")
        assert missing.returncode == 1 and "no attacker 'nobody'" in missing.stderr
        rc = p.wait(300)
    finally:
        stop_orchestrator(p)
    assert rc in (0, 1), "".join(lines)
    summary = json.loads((out / "summary.json").read_text())
    (jammed,) = summary["vehicles"][0]["attacks"]
    assert jammed["attacker"] == "jam" and 0.0 < jammed["start_s"] < jammed["end_s"] < 200.0
    events = [json.loads(x) for x in _recorded_events(out / "run.mcap")]
    assert [e["kind"] for e in events if e["source"] == "jammer/jam"] == ["attack_start", "attack_end"]
    assert p.survivors == []


def _recorded_events(path: Path) -> list[str]:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        return [m.data.decode() for _, c, m in make_reader(f).iter_messages() if "/event/" in c.topic]

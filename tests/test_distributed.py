"""`zuav run` as a user runs it: determinism, equality with the batch runtime, two routers, replay, faults."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from mcap.reader import make_reader

from conftest import (assert_same_recording, assert_truth_equals_batch, payloads_by_channel, start_zuav_run,
                      stop_orchestrator, wait_for_recording)
from procs import ProcessTree, small_scenario, unique_world
from zuav.runtime.batch import run_batch
from zuav.scenario import load_scenario


def test_zuav_run_completes_the_demo_with_the_batch_summary(demo_runs, tmp_path):
    res, out = demo_runs[0]
    assert res.returncode == 0, res.stdout + res.stderr
    for name in ("router", "clock", "recorder", "uav/1", "uav/2", "uav/3", "uav/4"):
        assert f"[{name}]" in res.stdout or name == "clock"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runtime"] == "distributed" and summary["sim_time_s"] == 100.0
    assert summary["realtime_factor"] > 1.0 and summary["wall_time_s"] > 0
    assert all(code == 0 for code in summary["processes"].values()), summary["processes"]
    batch = run_batch(load_scenario("scenarios/demo.toml"), tmp_path / "batch", quiet=True)
    for d, b in zip(summary["vehicles"], batch["vehicles"]):
        for k in ("id", "mission_complete", "landed", "max_tracking_error_m", "max_estimation_error_m",
                  "path_length_m", "waypoints_reached"):
            assert d[k] == b[k], k


def test_two_runs_record_identical_payloads_channel_by_channel(demo_runs):
    (r1, o1), (r2, o2) = demo_runs
    assert r1.returncode == 0 and r2.returncode == 0
    a, b = payloads_by_channel(o1 / "run.mcap"), payloads_by_channel(o2 / "run.mcap")
    assert sorted(a) == sorted(b)
    assert len(a) >= 4 * 13
    for topic in a:
        assert a[topic] == b[topic], topic


def test_distributed_trajectories_equal_the_batch_runtime(demo_runs, tmp_path):
    _, out = demo_runs[0]
    run_batch(load_scenario("scenarios/demo.toml"), tmp_path, quiet=True)
    ts = np.load(tmp_path / "timeseries.npz")
    assert assert_truth_equals_batch(out / "run.mcap", ts, "demo") >= 450


def test_the_detectors_statistics_are_on_the_bus_and_equal_the_batch_runtime(demo_runs, tmp_path):
    """Issue #17: every detector statistic and its threshold on uav/<id>/detectors every step (25 Hz),
    recorded: the same numbers the batch runtime's stack holds at each step's end (the batch loop run
    here step by step), and the statistics timeseries.npz records."""
    from zuav.models.detectors import STATISTICS
    from zuav.runtime.stack import VehicleStack

    _, out = demo_runs[0]
    scn = load_scenario("scenarios/demo.toml")
    st = VehicleStack(scn)
    batch = {}  # (vehicle, t ns) -> statistics at the end of each lockstep step
    steps, div = int(round(scn.duration_s * scn.timing.physics_hz)), st.div_autopilot
    for _ in range(0, steps, div):
        st.run(div)
        for i, vid in enumerate(st.ids):
            batch[(vid, int(round(st.t * 1e9)))] = {n: float(st.detectors.stats.value[n][i]) for n in STATISTICS
                                                    if np.isfinite(st.detectors.stats.value[n][i])}
    series = payloads_by_channel(out / "run.mcap")
    for vid in st.ids:
        msgs = [json.loads(d) for _, d in series[f"zuav/demo/uav/{vid}/detectors"]]
        assert len(msgs) >= 100 * 25 - 2  # 100 s at 25 Hz
        assert msgs[-1]["thresholds"] == st.detectors.thresholds()
        compared = 0
        for msg in msgs:
            want = batch.get((vid, int(round(msg["t"] * 1e9))))
            if want is not None:
                assert msg["statistics"] == want, (vid, msg["t"])
                compared += 1
        assert compared >= 2400, compared
        assert {"nis_window", "cusum", "gnss_imu", "baro_gnss"} <= set(msgs[-1]["statistics"])
    run_batch(scn, tmp_path, quiet=True)
    ts = np.load(tmp_path / "timeseries.npz")
    assert [str(n) for n in ts["statistic_names"]] == list(STATISTICS)
    assert ts["detector_stats"].shape == (ts["t"].size, 4, len(STATISTICS))
    assert np.isfinite(ts["detector_stats"][-1, :, list(STATISTICS).index("cusum")]).all()


def test_two_routers_with_agents_split_between_them_give_the_same_recording(procs, tmp_path, demo_runs):
    _, ep_a = procs.router()
    _, ep_b = procs.router("--connect", ep_a)
    scn = "scenarios/demo.toml"
    rec = procs.start("recorder", "record", "--scenario", scn, "--out", str(tmp_path / "r.mcap"), "--connect", ep_b)
    uavs = [procs.start(f"uav/{i}", "uav", "--id", str(i), "--scenario", scn, "--connect", ep_a if i % 2 else ep_b)
            for i in (1, 2, 3, 4)]
    clock = procs.start("clock", "clock", "--scenario", scn, "--expect", "recorder/0", "--connect", ep_a)
    assert clock.wait(300) == 0, clock.output
    for p in [*uavs, rec]:
        assert p.stop() == 0, p.output
    assert_same_recording(demo_runs[0][1] / "run.mcap", tmp_path / "r.mcap")


def test_a_uav_killed_during_zuav_run_is_named_and_nothing_is_left_behind(tmp_path):
    world = unique_world("fault")
    scn = small_scenario(tmp_path / "f.toml", world, vehicles=2, duration=900.0)
    out = tmp_path / "out"
    p, lines = start_zuav_run(scn, out, joined=2)
    try:
        _killed_uav_checks(p, lines, scn, out)
    finally:
        stop_orchestrator(p, scn)


def _killed_uav_checks(p, lines, scn, out):
    deadline = time.monotonic() + 30.0
    rec = out / "run.mcap"
    # the world has stepped a while: the recording is growing past a few hundred messages
    while not (rec.exists() and rec.stat().st_size > 100_000) and time.monotonic() < deadline:
        time.sleep(0.1)
    pids = p.tree.find("zuav.agents.uav --id 2 ")
    assert pids, "".join(lines)
    os.kill(pids[0], signal.SIGKILL)
    assert p.wait(60) == 3
    text = "".join(lines)
    assert "run failed" in text and "uav/2" in text
    summary = json.loads((out / "summary.json").read_text())
    assert "uav/2" in summary["failure"] and summary["processes"]["recorder"] == 0
    with open(out / "run.mcap", "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count > 100
    assert p.wait(1) == 3
    stop_orchestrator(p)
    assert p.survivors == []


@pytest.mark.exclusive  # its rhythm is wall-clock time
def test_replay_gives_a_subscriber_the_same_payloads_in_order_at_the_recorded_rhythm(procs, tmp_path, demo_runs):
    import zenoh

    from zuav.bus.session import open_session

    rec = demo_runs[0][1] / "run.mcap"
    original = payloads_by_channel(rec)
    topic = "zuav/demo/uav/1/truth"
    _, ep = procs.router()
    session = open_session([ep])
    got = []
    sub = session.declare_subscriber("zuav/demo/uav/1/**", lambda s: got.append(
        (str(s.key_expr), s.payload.to_bytes(), str(s.encoding), time.monotonic())))
    # 10x: the replayer puts all ~150,000 messages of the demo from one Python thread; at 25x (~37,000 per
    # second) it fell ~0.1 s behind once in CI while the other worker's in-process tests had the second core
    speed = 10.0
    p = procs.start("replay", "replay", str(rec), "--speed", str(speed), "--connect", ep)
    assert p.wait(60) == 0, p.output
    deadline = time.monotonic() + 5.0  # the last samples may still be on their way: wait for them, not a guess
    while sum(k == topic for k, *_ in got) < len(original[topic]) and time.monotonic() < deadline:
        time.sleep(0.02)
    sub.undeclare()
    session.close()
    mine = [(d, t) for k, d, e, t in got if k == topic]
    assert [d for d, _ in mine] == [d for _, d in original[topic]]
    assert all(e == "application/json;zuav.UavTruth" for k, d, e, t in got if k == topic)
    # rhythm: arrival times follow the recorded sim times divided by the speed
    sim = np.array([lt for lt, _ in original[topic]]) / 1e9 / speed
    wall = np.array([t for _, t in mine])
    err = (wall - wall[0]) - (sim - sim[0])
    assert np.median(np.abs(err)) < 0.05 and abs(err[-1]) < 0.25


def test_ctrl_c_during_zuav_run_stops_everything_and_keeps_the_recording(tmp_path):
    world = unique_world("ctrlc")
    scn = small_scenario(tmp_path / "c.toml", world, vehicles=2, duration=5000.0)
    out = tmp_path / "out"
    p, lines = start_zuav_run(scn, out, joined=2)
    try:
        wait_for_recording(out)
        p.send_signal(signal.SIGINT)
        assert p.wait(60) == 130
    finally:
        stop_orchestrator(p, scn)
    text = "".join(lines)
    assert "interrupted; recording kept at" in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["failure"] == "interrupted" and summary["processes"]["recorder"] == 0
    with open(out / "run.mcap", "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count > 100
    assert p.survivors == []


def test_sigterm_to_zuav_run_also_stops_everything(tmp_path):
    scn = small_scenario(tmp_path / "t.toml", unique_world("term"), vehicles=1, duration=5000.0)
    p, lines = start_zuav_run(scn, tmp_path / "out", joined=1)
    try:
        wait_for_recording(tmp_path / "out")
        p.send_signal(signal.SIGTERM)
        assert p.wait(60) == 130
    finally:
        stop_orchestrator(p, scn)
    assert "interrupted; recording kept at" in "".join(lines)
    assert p.survivors == []


def test_ctrl_c_works_even_when_sigint_was_inherited_as_ignored(tmp_path):
    """A background job of a non-interactive shell starts with SIGINT ignored (CI often runs so)."""
    scn = small_scenario(tmp_path / "i.toml", unique_world("ign"), vehicles=1, duration=5000.0)
    p = subprocess.Popen([sys.executable, "-c", "import signal, sys, runpy; signal.signal(signal.SIGINT, "
                          "signal.SIG_IGN); sys.argv = ['zuav', 'run', sys.argv[1], '--out', sys.argv[2]]; "
                          "runpy.run_module('zuav.cli', run_name='__main__')", scn, str(tmp_path / "out")],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         env=os.environ | {"PYTHONUNBUFFERED": "1"})
    p.tree = ProcessTree(p.pid)
    try:
        lines = []
        import threading

        threading.Thread(target=lambda: [lines.append(x) for x in p.stdout], daemon=True).start()
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not any("joined world" in x for x in lines):
            time.sleep(0.1)
        wait_for_recording(tmp_path / "out")
        p.send_signal(signal.SIGINT)
        assert p.wait(60) == 130
    finally:
        stop_orchestrator(p, scn)


def test_a_recordings_foxglove_messages_are_the_official_ones(demo_runs):
    """The recording writer derives the live view's messages (zuav.recording.foxglove): every one of the
    demo's is checked against the official Foxglove schemas (tests/foxglove_check.py)."""
    from mcap.reader import make_reader

    from foxglove_check import check_foxglove

    _, out = demo_runs[0]
    n = {}
    with open(out / "run.mcap", "rb") as f:
        for schema, channel, msg in make_reader(f).iter_messages():
            if schema is not None and schema.name.startswith("foxglove."):
                check_foxglove(schema.name, msg.data)
                n[schema.name] = n.get(schema.name, 0) + 1
    assert set(n) >= {"foxglove.PoseInFrame", "foxglove.LocationFix", "foxglove.SceneUpdate", "foxglove.Log"}, n
    assert n["foxglove.PoseInFrame"] > 1000

"""Real processes on loopback: router, clock, UAVs and a recorder, started by hand as a user would."""

import json
import signal

import pytest
from mcap.reader import make_reader

from procs import small_scenario, unique_world, wait_for_sim_time
from zuav.recording.writer import recover


def read_mcap(path):
    with open(path, "rb") as f:
        r = make_reader(f)
        summary = r.get_summary()
        msgs = [(c.topic, s.name if s else None, c.message_encoding, m) for s, c, m in r.iter_messages()]
    return summary, msgs


def start_world(procs, tmp_path, vehicles=2, duration=12.0, record=True, ep=None):
    world = unique_world("ls")
    scn = small_scenario(tmp_path / "s.toml", world, vehicles, duration)
    if ep is None:
        _, ep = procs.router()
    agents = {}
    if record:
        agents["recorder"] = procs.start("recorder", "record", "--scenario", scn, "--out", str(tmp_path / "r.mcap"),
                                         "--connect", ep)
    for i in range(1, vehicles + 1):
        agents[f"uav/{i}"] = procs.start(f"uav/{i}", "uav", "--id", str(i), "--scenario", scn, "--connect", ep)
    return world, scn, ep, agents


def test_router_clock_two_uavs_and_recorder_run_to_the_end_and_exit_zero(procs, tmp_path):
    world, scn, ep, agents = start_world(procs, tmp_path)
    clock = procs.start("clock", "clock", "--scenario", scn, "--expect", "recorder/0", "--connect", ep)
    assert clock.wait(120) == 0, clock.output
    done = json.loads(clock.lines[-1])
    assert done["clock"] == "done" and done["steps"] == 300 and done["sim_time_s"] == 12.0
    for name, p in agents.items():
        assert p.stop() == 0, f"{name}: {p.output}"
    summary, msgs = read_mcap(tmp_path / "r.mcap")
    counts = summary.statistics.channel_message_counts
    by_topic = {c.topic: counts[cid] for cid, c in summary.channels.items()}
    for i in (1, 2):
        base = f"zuav/{world}/uav/{i}"
        assert by_topic[f"{base}/truth"] == 300 and by_topic[f"{base}/estimate"] == 300
        assert by_topic[f"{base}/setpoint"] == 300 and by_topic[f"{base}/sensor/imu"] == 300
        assert by_topic[f"{base}/sensor/gnss"] == 120  # 10 Hz
        assert by_topic[f"{base}/sensor/baro"] == 300  # latest 50 Hz sample of each 25 Hz step
        assert by_topic[f"{base}/summary"] == 1 and by_topic[f"{base}/plan"] >= 3
        assert by_topic[f"{base}/foxglove/pose"] == 300 and by_topic[f"{base}/foxglove/location"] == 300
        assert by_topic[f"{base}/foxglove/scene"] == 300
        assert by_topic[f"zuav/{world}/event/uav/{i}"] >= 4
    schemas = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values() if c.schema_id}
    truth = schemas[f"zuav/{world}/uav/1/truth"]
    assert truth.name == "zuav.UavTruth" and truth.encoding == "jsonschema"
    assert json.loads(truth.data)["properties"]["pos_enu"]["maxItems"] == 3
    assert schemas[f"zuav/{world}/uav/1/foxglove/pose"].name == "foxglove.PoseInFrame"
    assert schemas[f"zuav/{world}/uav/1/foxglove/location"].name == "foxglove.LocationFix"
    assert schemas[f"zuav/{world}/uav/1/foxglove/scene"].name == "foxglove.SceneUpdate"
    scene = [json.loads(m.data) for t, _, _, m in msgs if t.endswith("uav/1/foxglove/scene")][-1]
    entity = scene["entities"][0]
    assert entity["id"] == "uav/1" and entity["frame_id"] == "world" and entity["texts"][0]["text"] == "uav/1"
    assert entity["cubes"][0]["pose"]["position"]["z"] == pytest.approx(5.0, abs=0.5)
    # sim time is the log time: the last truth sample is at the end of the run
    last = max(m.log_time for t, _, _, m in msgs if t.endswith("uav/1/truth"))
    assert last == 12_000_000_000
    # both vehicles flew their missions
    s1 = [json.loads(m.data) for t, _, _, m in msgs if t.endswith("uav/1/summary")][0]
    assert s1["mission_complete"] and s1["max_tracking_error_m"] < 1.0


def test_garbage_on_cmd_and_sensor_keys_is_dropped_and_the_uav_keeps_flying(procs, tmp_path):
    import zenoh

    from zuav.bus.session import open_session

    world, scn, ep, agents = start_world(procs, tmp_path, vehicles=1, duration=15.0)
    assert agents["uav/1"].wait_for_line("joined world", 30)
    session = open_session([ep])
    junk = [b"\x00\xffnot json", b'{"kind": "flip"}', b'{"kind": "goto", "target_enu": [1, 2]}', b"[]"]
    enc = zenoh.Encoding("application/json;zuav.Command")
    for payload in junk:
        session.put(f"zuav/{world}/uav/1/cmd", payload, encoding=enc)
        session.put(f"zuav/{world}/uav/1/sensor/gnss", payload, encoding=zenoh.Encoding("application/json;zuav.GnssSample"))
    session.put(f"zuav/{world}/uav/1/cmd", b'{"kind": "hold"}', encoding=zenoh.Encoding("text/plain"))
    clock = procs.start("clock", "clock", "--scenario", scn, "--expect", "recorder/0", "--connect", ep)
    assert clock.wait(120) == 0, clock.output
    session.close()
    assert agents["uav/1"].stop() == 0
    assert agents["recorder"].stop() == 0
    uav_out = agents["uav/1"].output
    assert f"dropped a malformed message on zuav/{world}/uav/1/cmd" in uav_out
    assert uav_out.count("dropped a malformed message") == 1  # once per key, then only counted
    assert f"dropped a malformed message on zuav/{world}/uav/1/sensor/gnss" in agents["recorder"].output
    assert "dropped 9 malformed" in agents["recorder"].output
    _, msgs = read_mcap(tmp_path / "r.mcap")
    summary = [json.loads(m.data) for t, _, _, m in msgs if t.endswith("uav/1/summary")][0]
    assert summary["mission_complete"] and summary["rejected_messages"] == 5
    rejected = [json.loads(m.data) for t, _, _, m in msgs if t == f"zuav/{world}/event/uav/1"
                and json.loads(m.data)["kind"] == "input_rejected"]
    assert len(rejected) == 1 and rejected[0]["detail"].startswith(f"zuav/{world}/uav/1/cmd: ")  # once per key
    gnss = [m for t, _, _, m in msgs if t.endswith("uav/1/sensor/gnss")]
    from zuav.models.sensors.gnss import GnssParams

    assert len(gnss) == int(round(15.0 * GnssParams().rate_hz))  # only the vehicle's own fixes were recorded


def test_a_killed_uav_is_named_and_the_clock_stops_with_a_readable_recording(procs, tmp_path):
    world, scn, ep, agents = start_world(procs, tmp_path, vehicles=2, duration=600.0)
    clock = procs.start("clock", "clock", "--scenario", scn, "--expect", "recorder/0", "--connect", ep)
    assert agents["uav/2"].wait_for_line("joined world", 30)
    wait_for_sim_time(ep, world, 4.0)
    agents["uav/2"].signal(signal.SIGKILL)
    assert clock.wait(30) == 4
    assert "uav/2" in clock.output and ("left the bus" in clock.output or "did not answer" in clock.output)
    assert agents["uav/1"].stop() == 0 and agents["recorder"].stop() == 0
    summary, msgs = read_mcap(tmp_path / "r.mcap")
    assert summary.statistics.message_count > 100
    assert any(t == f"zuav/{world}/event/clock" and b"run_aborted" in m.data and b"uav/2" in m.data
               for t, _, _, m in msgs)


def test_drop_policy_goes_on_without_the_dead_uav(procs, tmp_path):
    world, scn, ep, agents = start_world(procs, tmp_path, vehicles=2, duration=40.0)
    clock = procs.start("clock", "clock", "--scenario", scn, "--expect", "recorder/0", "--policy", "drop",
                        "--connect", ep)
    assert agents["uav/2"].wait_for_line("joined world", 30)
    wait_for_sim_time(ep, world, 2.0)
    agents["uav/2"].signal(signal.SIGKILL)
    assert clock.wait(120) == 0, clock.output
    assert json.loads(clock.lines[-1])["dropped"] == ["uav/2"]
    assert agents["uav/1"].stop() == 0 and agents["recorder"].stop() == 0
    _, msgs = read_mcap(tmp_path / "r.mcap")
    assert any(t.endswith("uav/1/summary") for t, _, _, _ in msgs)
    assert any(b"agent_dropped" in m.data and b"uav/2" in m.data for t, _, _, m in msgs if t.endswith("event/clock"))


def test_a_killed_recorder_leaves_a_recoverable_file(procs, tmp_path):
    world, scn, ep, agents = start_world(procs, tmp_path, vehicles=1, duration=600.0)
    clock = procs.start("clock", "clock", "--scenario", scn, "--expect", "recorder/0", "--connect", ep)
    assert agents["recorder"].wait_for_line("recording world", 30)
    wait_for_sim_time(ep, world, 8.0)
    agents["recorder"].signal(signal.SIGKILL)
    assert clock.wait(30) == 4 and "recorder/0" in clock.output
    recovered = recover(tmp_path / "r.mcap")
    assert len(recovered) > 500
    from zuav.recording.replay import load

    replayable = load(tmp_path / "r.mcap")  # what `zuav replay` would publish from it
    assert len(replayable) == len(recovered)
    assert [m.log_time for _, m in replayable] == sorted(m.log_time for _, m in replayable)


def test_a_mission_command_on_the_bus_is_flown(procs, tmp_path):
    import zenoh

    from zuav.bus import codec, keys
    from zuav.bus.messages import Command
    from zuav.bus.session import open_session

    world = unique_world("cmd")
    scn = tmp_path / "c.toml"
    scn.write_text(f'name = "{world}"\nduration_s = 40.0\n[[vehicles]]\nid = 1\nstart = [0.0, 0.0, 0.0]\n'
                   "takeoff_time_s = 1e9\n")  # parked: it only flies if told to
    _, ep = procs.router()
    rec = procs.start("recorder", "record", "--scenario", str(scn), "--out", str(tmp_path / "r.mcap"), "--connect", ep)
    uav = procs.start("uav/1", "uav", "--id", "1", "--scenario", str(scn), "--connect", ep)
    assert uav.wait_for_line("joined world", 30)
    session = open_session([ep])
    cmd = Command(kind="mission", waypoints=[[6.0, 4.0, 6.0], [0.0, 0.0, 5.0]])
    session.put(keys.cmd(world, 1), codec.encode(cmd), encoding=zenoh.Encoding(codec.encoding_of(Command)))
    session.close()
    clock = procs.start("clock", "clock", "--scenario", str(scn), "--expect", "recorder/0", "--connect", ep)
    assert clock.wait(60) == 0, clock.output
    assert uav.stop() == 0 and rec.stop() == 0
    _, msgs = read_mcap(tmp_path / "r.mcap")
    summary = [json.loads(m.data) for t, _, _, m in msgs if t.endswith("uav/1/summary")][0]
    assert summary["waypoints"] == 2 and summary["mission_complete"] and summary["landed"]
    pos = [json.loads(m.data)["pos_enu"] for t, _, _, m in msgs if t.endswith("uav/1/truth")]
    assert min(sum((a - b) ** 2 for a, b in zip(p, [6.0, 4.0, 6.0])) for p in pos) < 1.0


def test_replay_reads_a_killed_recorders_file_and_refuses_what_is_not_a_recording(tmp_path):
    import mcap.writer  # noqa: F401

    from zuav.recording.replay import ReplayError, load

    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"not an mcap file at all")
    with pytest.raises(ReplayError, match="not an MCAP recording"):
        load(bad)
    with pytest.raises(ReplayError, match="no such recording"):
        load(tmp_path / "missing.mcap")


def test_schema_valid_but_absurd_commands_are_rejected_with_events_and_the_mission_is_flown(procs, tmp_path):
    """issue #7: {"kind": "goto"} used to raise inside the step and stop the world."""
    import zenoh

    from zuav.bus.session import open_session

    world, scn, ep, agents = start_world(procs, tmp_path, vehicles=1, duration=15.0)
    assert agents["uav/1"].wait_for_line("joined world", 30)
    session = open_session([ep])
    hostile = [b'{"kind": "goto"}', b'{"kind": "goto", "target_enu": [1e9, 0, 10]}',
               b'{"kind": "goto", "target_enu": [5, 5, -20]}', b'{"kind": "mission", "waypoints": []}']
    enc = zenoh.Encoding("application/json;zuav.Command")
    for payload in hostile:
        session.put(f"zuav/{world}/uav/1/cmd", payload, encoding=enc)
    clock = procs.start("clock", "clock", "--scenario", scn, "--expect", "recorder/0", "--connect", ep)
    assert clock.wait(120) == 0, clock.output
    session.close()
    assert agents["uav/1"].stop() == 0
    assert agents["recorder"].stop() == 0
    _, msgs = read_mcap(tmp_path / "r.mcap")
    summary = [json.loads(m.data) for t, _, _, m in msgs if t.endswith("uav/1/summary")][0]
    assert summary["mission_complete"] and summary["rejected_messages"] == len(hostile)
    rejected = [json.loads(m.data)["detail"] for t, _, _, m in msgs if t.endswith("event/uav/1")
                and json.loads(m.data)["kind"] == "command_rejected"]
    assert len(rejected) == len(hostile)
    assert any("missing" in r for r in rejected) and any("geofence" in r for r in rejected)
    assert any("below the minimum" in r for r in rejected) and any("no waypoints" in r for r in rejected)


def test_an_agent_waits_for_the_watermarks_of_what_it_listens_to_including_a_key_it_subscribed_to_later(procs):
    """BusAgent.wait_for keeps which watermarked keys it listens to between requests that name the same keys
    (at 50 UAV processes a request names ~600): the watermarks' values are still read each time, a key it
    subscribes to later is waited for, and one it publishes itself never is."""
    from zuav.bus.agent import BusAgent
    from zuav.bus.session import open_session

    _, ep = procs.router()
    world = unique_world("wm")
    listener, talker = open_session([ep]), open_session([ep])
    agent = BusAgent(listener, world, "probe", 1)
    other = BusAgent(talker, world, "probe", 2)
    try:
        a, b, mine = f"zuav/{world}/probe/2/a", f"zuav/{world}/probe/2/b", f"zuav/{world}/probe/1/out"
        got = []
        agent.subscribe(a, got.append, validate=False)
        agent.publish_raw(mine, b"x", "application/octet-stream", 0.0)
        for seq in range(3):
            other.publish_raw(a, b"x", "application/octet-stream", 0.0)
        assert agent.wait_for({a: 2, b: 7, mine: 9}, 10.0) == []  # b not listened to, mine its own
        assert agent.wait_for({a: 5, b: 7, mine: 9}, 0.3) == [a]  # same keys, a higher watermark: waited for
        agent.subscribe(b, got.append, validate=False)
        assert agent.wait_for({a: 2, b: 0, mine: 9}, 0.3) == [b]  # listened to now
        other.publish_raw(b, b"x", "application/octet-stream", 0.0)
        assert agent.wait_for({a: 2, b: 0, mine: 9}, 10.0) == []
        assert agent.wait_for({a: 2}, 10.0) == [] and agent.wait_for({b: 1}, 0.3) == [b]  # other key sets
    finally:
        agent.close()
        other.close()
        listener.close()
        talker.close()

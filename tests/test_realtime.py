"""`zuav up`: a world in real time that people and tools join (status, echo), stopped with Ctrl-C."""

import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest
from mcap.reader import make_reader

from conftest import stop_orchestrator
from procs import ProcessTree, small_scenario, unique_world, wait_for_sim_time
from zuav.bus.session import free_tcp_port, wait_for_tcp

pytestmark = pytest.mark.exclusive  # real time: zuav up and real-time clocks, waits on wall-clock deadlines


def cli(*args, timeout=30):
    return subprocess.run([sys.executable, "-m", "zuav.cli", *args], capture_output=True, text=True, timeout=timeout)


def test_zuav_up_runs_in_real_time_and_tools_can_join_until_ctrl_c(tmp_path):
    world = unique_world("up")
    scn = small_scenario(tmp_path / "u.toml", world, vehicles=2, duration=9999.0)
    port = free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    p = subprocess.Popen([sys.executable, "-m", "zuav.cli", "up", scn, "--listen", ep, "--out", str(tmp_path / "o")],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         env=os.environ | {"PYTHONUNBUFFERED": "1"})
    p.tree = ProcessTree(p.pid)
    lines = []
    threading.Thread(target=lambda: [lines.append(x) for x in p.stdout], daemon=True).start()
    try:
        assert wait_for_tcp("127.0.0.1", port, 30)
        deadline = time.monotonic() + 60
        agents = ""
        while time.monotonic() < deadline:
            agents = cli("status", "--world", world, "--connect", ep).stdout.split()
            if {"uav/1", "uav/2", "recorder/0", "clock/0"} <= set(agents):
                break
            time.sleep(0.5)
        assert {"uav/1", "uav/2", "recorder/0", "clock/0"} <= set(agents), "".join(lines)
        t0 = time.monotonic()
        echo = cli("echo", f"zuav/{world}/uav/1/truth", "--count", "51", "--connect", ep)
        elapsed = time.monotonic() - t0
        rows = [json.loads(line.split(" ", 1)[1]) for line in echo.stdout.splitlines()]
        assert len(rows) == 51
        sim_span = rows[-1]["t"] - rows[0]["t"]
        assert abs(sim_span - 2.0) < 1e-6  # 25 Hz of sim time...
        assert 1.9 < elapsed < 15.0  # ...arriving no faster than the wall clock
    finally:
        p.send_signal(signal.SIGINT)
        try:
            rc = p.wait(60)
        finally:
            stop_orchestrator(p, scn)
    assert rc == 0, "".join(lines)
    assert "interrupted; recording kept" in "".join(lines)
    with open(tmp_path / "o" / "run.mcap", "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count > 100
    # Ctrl-C used to leave a summary.json with no vehicles and sim_time_s 0 after minutes of flight
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert [v["id"] for v in summary["vehicles"]] == [1, 2], summary
    assert summary["sim_time_s"] > 2.0 and summary["vehicles"][0]["path_length_m"] > 0.0
    # in real time (no step replies to hand positions on) each vehicle hears the other's truth and judges
    # the pair: both report the same separation (lockstep: tests/test_referee.py)
    seps = [v["min_separation_m"] for v in summary["vehicles"]]
    assert all(s is not None and 0.0 < s < 100.0 for s in seps), seps
    assert p.survivors == []


def test_status_and_echo_say_clearly_when_nothing_is_there(procs):
    _, ep = procs.router()
    res = cli("status", "--world", "nobody-here", "--connect", ep)
    assert res.returncode == 1 and "no live agents in world nobody-here" in res.stdout
    res = cli("status", "--world", "x", "--connect", f"tcp/127.0.0.1:{free_tcp_port()}")
    assert res.returncode == 2 and "cannot join the Zenoh bus at tcp/127.0.0.1:" in res.stderr


def test_the_deployed_router_config_loads_and_agents_join_it(procs, tmp_path):
    import re
    from pathlib import Path

    port = free_tcp_port()
    conf = Path(__file__).resolve().parent.parent / "deploy" / "router.json5"
    text = re.sub(r"tcp/0\.0\.0\.0:7447", f"tcp/127.0.0.1:{port}", conf.read_text())
    (tmp_path / "r.json5").write_text(text)
    procs.start("router", "router", "--config", str(tmp_path / "r.json5"))
    assert wait_for_tcp("127.0.0.1", port, 15)
    client = tmp_path / "client.json5"
    client.write_text(f'{{ mode: "client", connect: {{ endpoints: ["tcp/127.0.0.1:{port}"] }}, '
                      'scouting: { multicast: { enabled: false } } }')
    uav = procs.start("uav", "uav", "--id", "9", "--world", "cfg", "--config", str(client))
    assert uav.wait_for_line("uav/9 joined world cfg", 30), uav.output
    res = cli("status", "--world", "cfg", "--config", str(client))
    assert res.stdout.split()[:2] == ["uav/9", "joining"]  # alive, not stepped yet (no clock in this world)


def test_a_uav_id_missing_from_the_scenario_is_a_clear_error(procs, tmp_path):
    _, ep = procs.router()
    res = cli("uav", "--id", "9", "--scenario", "scenarios/demo.toml", "--connect", ep)
    assert res.returncode == 2
    assert "scenarios/demo.toml: vehicles: no vehicle with id 9 (ids: 1, 2, 3, 4)" in res.stderr


def test_a_uav_started_by_hand_joins_a_running_world_takes_off_and_flies_where_it_is_told(tmp_path):
    """issue #7: `zuav uav --id 5 --world W` beside `zuav up` used to fail every tick ("out of step")."""
    from zuav.bus import codec, keys
    from zuav.bus import messages as m
    from zuav.bus.session import open_session

    world = unique_world("join")
    scn = small_scenario(tmp_path / "j.toml", world, vehicles=1, duration=9999.0)
    port = free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    p = subprocess.Popen([sys.executable, "-m", "zuav.cli", "up", scn, "--listen", ep, "--no-record"],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         env=os.environ | {"PYTHONUNBUFFERED": "1"})
    p.tree = ProcessTree(p.pid)
    lines = []
    threading.Thread(target=lambda: [lines.append(x) for x in p.stdout], daemon=True).start()
    late = None
    session = None
    try:
        assert wait_for_tcp("127.0.0.1", port, 30)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and "uav/1  stepping" not in cli("status", "--world", world, "--connect", ep).stdout:
            time.sleep(0.3)
        wait_for_sim_time(ep, world, 1.5)  # the world is past 1 s when the late UAV starts (a fast machine gets
        #   "stepping" sooner)
        late = subprocess.Popen([sys.executable, "-m", "zuav.cli", "uav", "--id", "5", "--world", world, "--connect", ep],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True,
                                env=os.environ | {"PYTHONUNBUFFERED": "1"})
        session = open_session([ep])
        truth, events = [], []
        session.declare_subscriber(keys.truth(world, 5), lambda s: truth.append(json.loads(s.payload.to_bytes())))
        session.declare_subscriber(keys.event(world, "uav/5"), lambda s: events.append(json.loads(s.payload.to_bytes())))
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not truth:
            time.sleep(0.1)
        assert truth, "the late UAV never stepped"
        assert truth[0]["t"] > 1.0  # it entered at the world's time, not at 0
        status = cli("status", "--world", world, "--connect", ep).stdout
        assert "uav/5  stepping" in status, status
        cmd = keys.cmd(world, 5)
        enc = codec.encoding_of(m.Command)
        import zenoh

        session.put(cmd, codec.encode(m.Command(kind="takeoff", altitude=6.0)), encoding=zenoh.Encoding(enc))
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not (truth and truth[-1]["pos_enu"][2] > 5.0):
            time.sleep(0.2)
        assert truth[-1]["pos_enu"][2] > 5.0, truth[-1]
        goal = [8.0, 4.0, 6.0]
        session.put(cmd, codec.encode(m.Command(kind="goto", target_enu=goal)), encoding=zenoh.Encoding(enc))
        deadline = time.monotonic() + 40
        near = lambda: sum((a - b) ** 2 for a, b in zip(truth[-1]["pos_enu"], goal)) ** 0.5 < 1.0  # noqa: E731
        while time.monotonic() < deadline and not near():
            time.sleep(0.2)
        assert near(), truth[-1]
        assert any(e["kind"] == "joined" for e in events)
    finally:
        if session is not None:
            session.close()
        if late is not None:
            os.killpg(late.pid, signal.SIGTERM)
            late.wait(20)
        p.send_signal(signal.SIGINT)
        try:
            p.wait(60)
        finally:
            stop_orchestrator(p)
    assert p.survivors == []


def test_in_real_time_a_uav_that_missed_ticks_catches_up_and_says_it_was_lagging(procs, tmp_path):
    """issue #7: a UAV that missed one tick used to fail every later one ("out of step")."""
    import zenoh

    from zuav.bus import codec, keys
    from zuav.bus import messages as m
    from zuav.bus.session import open_session
    from zuav.bus.tools import agent_states

    world = unique_world("lag")
    scn = small_scenario(tmp_path / "l.toml", world, vehicles=1, duration=9999.0)
    _, ep = procs.router()
    uav = procs.start("uav/1", "uav", "--id", "1", "--scenario", scn, "--connect", ep)
    assert uav.wait_for_line("joined world", 60), uav.output
    session = open_session([ep])
    try:
        truth = []
        session.declare_subscriber(keys.truth(world, 1), lambda s: truth.append(json.loads(s.payload.to_bytes())))
        tick = session.declare_publisher(keys.clock_tick(world), encoding=zenoh.Encoding(codec.encoding_of(m.StepRequest)))

        def send(k):
            tick.put(codec.encode(m.StepRequest(k=k, t=k * 0.04, dt=0.04)), attachment=codec.pack_stamp(k, k * 0.04, "clock"))

        def wait_truth(n):
            deadline = time.monotonic() + 10
            while len(truth) < n and time.monotonic() < deadline:
                time.sleep(0.05)
            assert len(truth) >= n, truth

        send(0)
        wait_truth(1)
        send(10)  # ticks 1..9 never arrived
        wait_truth(2)
        assert abs(truth[-1]["t"] - 0.44) < 1e-9  # it stepped through the missed ticks to this one's end
        st = agent_states(session, world)["uav/1"]
        assert st.state == "lagging" and "behind the clock" in st.detail
        send(11)
        wait_truth(3)
        assert abs(truth[-1]["t"] - 0.48) < 1e-9
        assert agent_states(session, world)["uav/1"].state == "stepping"
    finally:
        session.close()

"""`zuav up`: a world in real time that people and tools join (status, echo), stopped with Ctrl-C."""

import json
import os
import signal
import subprocess
import sys
import threading
import time

from mcap.reader import make_reader

from conftest import stop_orchestrator
from procs import ProcessTree, small_scenario, unique_world
from zuav.bus.session import free_tcp_port, wait_for_tcp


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
    assert res.stdout.split() == ["uav/9"]


def test_a_uav_id_missing_from_the_scenario_is_a_clear_error(procs, tmp_path):
    _, ep = procs.router()
    res = cli("uav", "--id", "9", "--scenario", "scenarios/demo.toml", "--connect", ep)
    assert res.returncode == 2
    assert "scenarios/demo.toml: vehicles: no vehicle with id 9 (ids: 1, 2, 3, 4)" in res.stderr

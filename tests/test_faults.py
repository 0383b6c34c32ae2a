"""Faults of the runtime itself (issue #7): a dead orchestrator leaves no orphans, `--policy drop`
finishes a run without a dead vehicle, and nobody can jump a vehicle with a forged step request."""

import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from conftest import start_zuav_run, stop_orchestrator, wait_for_recording
from procs import ProcessTree, small_scenario, unique_world
from zuav.bus.session import free_tcp_port, wait_for_tcp
from zuav.runtime.agentproc import SHUTDOWN_GRACE_S


def wait_until(cond, timeout: float, period: float = 0.1) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(period)
    return cond()


def test_sigkilled_zuav_run_leaves_no_process_behind(tmp_path):
    scn = small_scenario(tmp_path / "k.toml", unique_world("orph"), vehicles=2, duration=5000.0)
    p, lines = start_zuav_run(scn, tmp_path / "out", joined=2)
    try:
        assert len(p.tree.find("zuav.agents.")) >= 5, "".join(lines)  # router, clock, 2 UAVs, recorder
        wait_for_recording(tmp_path / "out")  # stepping, with messages in the file: then pull the plug
        p.kill()  # SIGKILL: no chance to stop its children itself
        p.wait(10)
        assert wait_until(lambda: not p.tree.alive(), 10.0), p.tree.alive()
    finally:
        stop_orchestrator(p)
    assert p.survivors == []
    # the recorder was stopped by a signal, not killed: its file is finalised and readable
    from mcap.reader import make_reader

    with open(tmp_path / "out" / "run.mcap", "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count > 0


@pytest.mark.exclusive  # zuav up on the default MAVLink ports
def test_sigkilled_zuav_up_leaves_no_process_behind(tmp_path):
    scn = small_scenario(tmp_path / "u.toml", unique_world("orphup"), vehicles=1, duration=9999.0)
    port = free_tcp_port()
    p = subprocess.Popen([sys.executable, "-m", "zuav.cli", "up", scn, "--listen", f"tcp/127.0.0.1:{port}",
                          "--out", str(tmp_path / "o")], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True, env=os.environ | {"PYTHONUNBUFFERED": "1"})
    p.tree = ProcessTree(p.pid)
    lines = []
    threading.Thread(target=lambda: [lines.append(x) for x in p.stdout], daemon=True).start()
    try:
        assert wait_for_tcp("127.0.0.1", port, 30)
        assert wait_until(lambda: any("joined world" in x for x in lines), 60), "".join(lines)
        p.send_signal(signal.SIGKILL)
        p.wait(10)
        # an agent sees its orchestrator gone within 0.5 s and then has SHUTDOWN_GRACE_S before it is forced out
        assert wait_until(lambda: not p.tree.alive(), SHUTDOWN_GRACE_S + 5.0), p.tree.alive()
    finally:
        stop_orchestrator(p)
    assert p.survivors == []


def test_policy_drop_finishes_the_run_without_the_dead_vehicle_and_says_when(tmp_path):
    world = unique_world("drop")
    scn = small_scenario(tmp_path / "d.toml", world, vehicles=2, duration=12.0)
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "zuav.cli", "run", scn, "--out", str(out), "--policy", "drop",
                          "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         env=os.environ | {"PYTHONUNBUFFERED": "1"})
    p.tree = ProcessTree(p.pid)
    lines = []
    threading.Thread(target=lambda: [lines.append(x) for x in p.stdout], daemon=True).start()
    try:
        assert wait_until(lambda: sum("joined world" in x for x in lines) >= 2, 60), "".join(lines)
        rec = out / "run.mcap"
        assert wait_until(lambda: rec.exists() and rec.stat().st_size > 50_000, 60)
        victim = p.tree.find("zuav.agents.uav --id 2 ")
        assert victim, "".join(lines)
        os.kill(victim[0], signal.SIGKILL)
        rc = p.wait(120)
    finally:
        stop_orchestrator(p)
    text = "".join(lines)
    assert rc in (0, 1), text  # completed (1: uav/2's mission is incomplete by definition)
    summary = json.loads((out / "summary.json").read_text())
    assert "failure" not in summary, summary
    assert list(summary["dropped"]) == ["uav/2"] and 0.0 < summary["dropped"]["uav/2"] < 12.0
    assert [v["id"] for v in summary["vehicles"]] == [1] and summary["vehicles"][0]["mission_complete"]
    assert summary["sim_time_s"] == 12.0
    assert p.survivors == []


def test_a_step_request_with_another_dt_is_refused_and_the_vehicle_does_not_jump(procs, tmp_path):
    from zuav.bus import codec, keys
    from zuav.bus import messages as m
    from zuav.bus.session import open_session

    world = unique_world("jump")
    scn = small_scenario(tmp_path / "j.toml", world, vehicles=1, duration=10.0)
    _, ep = procs.router()
    uav = procs.start("uav/1", "uav", "--id", "1", "--scenario", scn, "--connect", ep)
    assert uav.wait_for_line("joined world", 60), uav.output
    session = open_session([ep])
    try:
        got = []
        session.declare_subscriber(keys.truth(world, 1), lambda s: got.append(json.loads(s.payload.to_bytes())))

        def step(k, t, dt):
            req = m.StepRequest(k=k, t=t, dt=dt)
            replies = list(session.get(keys.step(world, "uav", 1), payload=codec.encode(req), timeout=10.0))
            return codec.decode(replies[0].ok.payload.to_bytes(), m.StepReply)

        assert step(0, 0.0, 0.04).error == ""
        forged = step(1, 0.04, 30.0)  # the observer-certificate attack of issue #7
        assert "refused" in forged.error and "dt = 30.0" in forged.error
        assert step(1, 0.04, 0.04).error == ""  # the real clock's next step still works
        assert wait_until(lambda: len(got) >= 2, 10)
        assert [round(x["t"], 6) for x in got] == [0.04, 0.08]  # never at t = 30
    finally:
        session.close()

"""Issue #16, installs and exits: the package holds every subpackage, the image copies every package
folder, and each way a run can end has its documented exit code and a message (real processes)."""

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import setuptools

from conftest import stop_orchestrator
from procs import ProcessTree, small_scenario, unique_world

ROOT = Path(__file__).resolve().parent.parent


def _setup_kwargs() -> dict:
    """What setup.py hands setuptools (its package discovery), without building anything."""
    got = {}
    real = setuptools.setup
    setuptools.setup = lambda **kw: got.update(kw)
    cwd = os.getcwd()
    try:
        os.chdir(ROOT)
        exec(compile((ROOT / "setup.py").read_text(), "setup.py", "exec"), {"__name__": "__main__"})
    finally:
        os.chdir(cwd)
        setuptools.setup = real
    return got


def test_every_package_folder_of_the_tree_is_installed():
    """pyproject.toml used to list packages by hand and left out zuav.mavlink."""
    kw = _setup_kwargs()
    want = set()
    for folder, name in (("zuav", "zuav"), ("agents", "zuav.agents"), ("attacks", "zuav.attacks")):
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder).parts
            want.add(".".join((name, *rel)))
    assert "zuav.mavlink" in want and set(kw["packages"]) == want
    assert kw["package_dir"] == {"zuav.agents": "agents", "zuav.attacks": "attacks"}


def test_the_image_copies_every_package_folder_and_installs_without_its_sources():
    """deploy/Dockerfile never copied attacks/ and did not build."""
    text = (ROOT / "deploy" / "Dockerfile").read_text()
    copied = set(re.findall(r"^COPY (\S+) ", text, re.M)) | {w for line in re.findall(r"^COPY (.+)$", text, re.M)
                                                             for w in line.split()[:-1]}
    for folder in ("zuav", "agents", "attacks", "setup.py", "pyproject.toml"):
        assert folder in copied, folder
    assert "python -P" in text  # the warm-up compiles the installed package, not the copied sources


def test_agents_start_isolated_from_the_working_directory(tmp_path):
    """A zuav/ folder where the user stands used to take over the agents' imports."""
    from zuav.runtime.agentproc import AgentSpec

    cmd = AgentSpec("uav", "1", "w").command()
    assert cmd[1] == "-P"
    decoy = tmp_path / "zuav"
    decoy.mkdir()
    (decoy / "__init__.py").write_text("raise SystemExit('the decoy was imported')")
    res = subprocess.run([sys.executable, "-P", "-m", "zuav.agents.uav", "--help"], cwd=tmp_path, capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 0 and "decoy" not in res.stderr, res.stderr


def test_a_realtime_clock_whose_agent_never_joins_says_so_without_a_traceback(procs):
    _, ep = procs.router()
    world = unique_world("nojoin")
    c = procs.start("clock", "clock", "--world", world, "--realtime", "--forever", "--expect", "uav/9",
                    "--start-timeout", "2", "--connect", ep)
    assert c.wait(60) == 3, c.output
    assert "uav/9" in c.output and "Traceback" not in c.output


def test_an_abort_names_every_lost_agent_and_a_hand_started_agent_leaves_when_its_world_ends(procs, tmp_path):
    world = unique_world("lost")
    scn = small_scenario(tmp_path / "s.toml", world, vehicles=3, duration=600.0)
    _, ep = procs.router()
    uavs = [procs.start(f"uav/{i}", "uav", "--id", str(i), "--scenario", scn, "--connect", ep) for i in (1, 2, 3)]
    for u in uavs:
        assert u.wait_for_line("joined world", 60), u.output
    for u in uavs[:2]:  # two stop answering before the first step (stopped, not gone): both time out in it
        os.kill(u.p.pid, signal.SIGSTOP)
    clock = procs.start("clock", "clock", "--scenario", scn, "--step-timeout", "3", "--connect", ep)
    try:
        assert clock.wait(60) == 4, clock.output
        assert "uav/1" in clock.output and "uav/2" in clock.output, clock.output
    finally:
        for u in uavs[:2]:
            os.kill(u.p.pid, signal.SIGCONT)
    # a lockstep world that ends lets its hand-started agents go
    world2 = unique_world("ends")
    scn2 = small_scenario(tmp_path / "e.toml", world2, vehicles=1, duration=3.0)
    u = procs.start("uav/1", "uav", "--id", "1", "--scenario", scn2, "--connect", ep)
    assert u.wait_for_line("joined world", 60)
    c2 = procs.start("clock", "clock", "--scenario", scn2, "--connect", ep)
    assert c2.wait(60) == 0, c2.output
    assert u.wait(30) == 0 and "leaving" in u.output


def test_zuav_run_exits_4_when_the_clock_ends_the_run_because_an_agent_stopped_answering(tmp_path):
    world = unique_world("stall")
    scn = small_scenario(tmp_path / "s.toml", world, vehicles=2, duration=900.0)
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "zuav.cli", "run", scn, "--out", str(out), "--no-progress",
                          "--step-timeout", "3"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         env=os.environ | {"PYTHONUNBUFFERED": "1"})
    p.tree = ProcessTree(p.pid)
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(x) for x in p.stdout], daemon=True).start()
    stopped = []
    try:
        deadline = time.monotonic() + 60
        rec = out / "run.mcap"
        while not (rec.exists() and rec.stat().st_size > 50_000) and time.monotonic() < deadline:
            time.sleep(0.1)
        pids = p.tree.find("zuav.agents.uav --id 2 ")
        assert pids, "".join(lines)
        os.kill(pids[0], signal.SIGSTOP)
        stopped = pids[:1]
        assert p.wait(90) == 4, "".join(lines)
    finally:
        for pid in stopped:
            try:
                os.kill(pid, signal.SIGCONT)
            except ProcessLookupError:
                pass
        stop_orchestrator(p)
    text = "".join(lines)
    assert "uav/2" in text and "did not answer" in text
    summary = json.loads((out / "summary.json").read_text())
    assert "uav/2" in summary["failure"]


_HANG_ON_CLOSE = '''
import os
import time

_who = os.environ.get("ZUAV_TEST_HANG_ON_CLOSE")
if _who:
    import zuav.bus.agent as _agent

    _close = _agent.BusAgent.close

    def close(self):
        if self.name == _who:
            time.sleep(60)  # far beyond the grace: only the deadline ends this process
        _close(self)

    _agent.BusAgent.close = close
'''


def test_an_agent_that_hangs_closing_is_dumped_and_ended_and_the_finished_run_keeps_its_result(tmp_path):
    """CI once failed a finished, fully recorded run because uav/4 took more than 8 s to close after it.
    The hang is made here by a sitecustomize on PYTHONPATH that patches one agent's close (the agents'
    -P keeps PYTHONPATH); the agent itself, the deadline and the orchestrator are the real ones."""
    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(_HANG_ON_CLOSE)
    scn = small_scenario(tmp_path / "s.toml", unique_world("hang"), vehicles=2)
    env = os.environ | {"PYTHONUNBUFFERED": "1", "ZUAV_TEST_HANG_ON_CLOSE": "uav/2",
                        "PYTHONPATH": os.pathsep.join(filter(None, [str(hook), os.environ.get("PYTHONPATH")]))}
    t0 = time.monotonic()
    res = subprocess.run([sys.executable, "-m", "zuav.cli", "run", scn, "--out", str(tmp_path / "out"), "--no-progress"],
                         capture_output=True, text=True, timeout=180, env=env)
    out = res.stdout + res.stderr
    assert res.returncode == 0, out
    assert time.monotonic() - t0 < 60  # ended by its deadline, not the 60-s sleep
    assert "[uav/2] zuav: shutdown took longer than 8 s" in out and "Where each thread was" in out, out
    assert re.search(r"\[uav/2\] .*in close", out), out  # the dump shows where it hung
    assert "warning: uav/2 did not close within 8 s" in out, out
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["slow_to_stop"] == {"uav/2": 5} and summary["processes"]["uav/2"] == 5
    assert {v["id"] for v in summary["vehicles"]} == {1, 2} and "failure" not in summary

"""Agents forked from the zygote (zuav.runtime.zygote): the same programs as their commands start, adopted by
the orchestrator, their own process groups and command lines, their exit codes and output, and the same
recording as agents started from their commands."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

from conftest import payloads_by_channel, zuav_run

# Run in a process of its own: a zygote is forked from a process with one thread (pytest's workers run
# several), exactly as `zuav run` does it.
PROBE = textwrap.dedent(r"""
    import json, os, signal, sys, time
    from zuav.runtime.agentproc import AgentSpec
    from zuav.runtime.zygote import Zygote, available
    from zuav.bus.session import free_tcp_port

    assert available(), "one thread, Linux: the zygote can be used"
    z = Zygote(("zuav.agents.router", "zuav.agents.uav"))
    out = {"orchestrator": os.getpid()}

    def lines_until(p, text, timeout=60):
        got, deadline = [], time.monotonic() + timeout
        while time.monotonic() < deadline:
            line = p.stdout.readline()
            if not line:
                break
            got.append(line.rstrip("\n"))
            if text in line:
                break
        return got

    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    spec = AgentSpec("router", "0", "w", (ep,))
    env = dict(os.environ, PYTHONUNBUFFERED="1", ZUAV_ORCHESTRATOR_PID=str(os.getpid()), ZUAV_PROBE="seen")
    r = z.spawn(spec.kind, spec.argv(), spec.command(), env)
    out["router_lines"] = lines_until(r, "listening on")
    with open(f"/proc/{r.pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    out["router_ppid"], out["router_pgid"] = int(fields[1]), int(fields[2])
    out["router_pid"] = r.pid
    out["router_cmdline"] = open(f"/proc/{r.pid}/cmdline", "rb").read().replace(b"\0", b" ").decode().strip()
    out["router_running"] = r.poll() is None
    os.killpg(r.pid, signal.SIGTERM)
    out["router_code"] = r.wait(20)

    # refused arguments: the parser's usage message and exit code 2, as from the command
    bad = z.spawn("uav", ["--world", "w"], [sys.executable, "-P", "-m", "zuav.agents.uav", "--world", "w"], env)
    out["bad_code"] = bad.wait(30)
    out["bad_output"] = bad.stdout.read()

    # a scenario that is not there: zuav's own error message, exit 2
    spec = AgentSpec("uav", "1", "w", (ep,), {"scenario": "/nonexistent/s.toml"})
    gone = z.spawn(spec.kind, spec.argv(), spec.command(), env)
    out["missing_code"] = gone.wait(30)
    out["missing_output"] = gone.stdout.read()
    # a zygote that is gone: the supervisor says so and starts the agent from its command instead
    from zuav.runtime.supervisor import Supervisor
    os.kill(z.pid, signal.SIGKILL)
    os.waitpid(z.pid, 0)
    said = []
    sup = Supervisor(on_line=lambda n, line: said.append(line) or True, zygote=z)
    sup.say = said.append
    ep2 = f"tcp/127.0.0.1:{free_tcp_port()}"
    spec = AgentSpec("router", "0", "w", (ep2,))
    p = sup.start("router", spec.command(), spec)
    out["fallback_said"] = said[:1]
    out["fallback_popen"] = type(p).__name__
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and not any("listening on" in x for x in said):
        time.sleep(0.05)
    out["fallback_lines"] = said[1:]
    sup.stop_all()
    z.close()
    print(json.dumps(out))
""")


def test_the_zygote_forks_agents_that_are_their_commands_own_programs(tmp_path):
    p = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=180,
                       cwd=tmp_path, env=os.environ | {"PYTHONUNBUFFERED": "1"})
    assert p.returncode == 0, p.stdout + p.stderr
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert any("listening on" in line for line in out["router_lines"]), out["router_lines"]
    assert out["router_ppid"] == out["orchestrator"], "adopted by the orchestrator (its subreaper)"
    assert out["router_pgid"] == out["router_pid"], "a process group of its own, as start_new_session gives"
    assert out["router_cmdline"].endswith(f"-P -m zuav.agents.router --listen {out['router_lines'][-1].split()[-1]}")
    assert out["router_running"]
    assert out["router_code"] in (0, 130), out
    assert out["bad_code"] == 2 and "the following arguments are required: --id" in out["bad_output"], out
    assert out["missing_code"] == 2 and "zuav: error:" in out["missing_output"], out
    assert "could not fork it" in out["fallback_said"][0] and out["fallback_popen"] == "Popen", out
    assert any("listening on" in line for line in out["fallback_lines"]), out


def test_forked_and_command_started_agents_record_the_same_world(tmp_path):
    """The same short run with agents forked (the default) and started from their commands: every truth,
    estimate and sensor message identical."""
    scn = tmp_path / "two.toml"
    scn.write_text(textwrap.dedent("""
        name = "zygote-two"
        duration_s = 6.0
        seed = 11
        [[vehicles]]
        id = 1
        start = [0.0, 0.0, 0.0]
        takeoff_time_s = 0.5
        mission = [[4.0, 0.0, 3.0]]
        [[vehicles]]
        id = 2
        start = [6.0, 0.0, 0.0]
        takeoff_time_s = 0.5
        mission = [[6.0, 4.0, 3.0]]
    """))
    runs = {}
    for mode in ("1", "0"):
        out = tmp_path / f"fork{mode}"
        p = zuav_run(str(scn), "--out", str(out), "--no-progress", env={"ZUAV_FORK_AGENTS": mode})
        assert p.returncode == 0, p.stdout + p.stderr
        runs[mode] = payloads_by_channel(out / "run.mcap")
        summary = json.loads((out / "summary.json").read_text())
        assert [v["id"] for v in summary["vehicles"]] == [1, 2]
        assert summary["agents_started"] == ("forked" if mode == "1" else "from commands")
    forked, started = runs["1"], runs["0"]
    compared = [c for c in started if "/uav/" in c and not c.endswith("/summary")]
    assert len(compared) >= 10, sorted(started)
    for c in compared:
        assert forked[c] == started[c], c


# An agent the zygote forks waits for the orchestrator (a child subreaper) to adopt it once the middle
# process exits. One adopted by anything else was forked as the orchestrator died: it must leave at once,
# not wait out the adoption timeout first (a SIGKILLed `zuav up` left such an agent behind for ~13 s).
ADOPTION = textwrap.dedent(r"""
    import os, sys, time
    from zuav.runtime.zygote import _PR_SET_CHILD_SUBREAPER, _await_adoption, prctl

    subreaper = sys.argv[1] == "subreaper"
    if subreaper:
        assert prctl(_PR_SET_CHILD_SUBREAPER, 1)
    orchestrator = os.getpid()
    r, w = os.pipe()
    middle = os.fork()
    if middle == 0:
        me = os.getpid()  # as the zygote's middle process passes its pid (the agent's getppid() races its exit)
        if os.fork() == 0:  # the agent: it says whether it was adopted, then ends (the pipe closes)
            os.close(r)
            _await_adoption(me, orchestrator, timeout_s=30.0)
            os.write(w, b"adopted" if os.getppid() == orchestrator else b"timed out")
            os._exit(0)
        os._exit(0)  # the middle process leaves at once
    os.close(w)
    os.waitpid(middle, 0)
    t0 = time.monotonic()
    said = b""
    while chunk := os.read(r, 64):
        said += chunk
    print(said.decode() or "left", round(time.monotonic() - t0, 2))
    if subreaper:
        os.wait()  # our adopted child
""")


def test_a_forked_agent_leaves_at_once_when_the_orchestrator_that_should_adopt_it_is_gone():
    adopted = subprocess.run([sys.executable, "-c", ADOPTION, "subreaper"], capture_output=True, text=True, timeout=60)
    assert adopted.returncode == 0, adopted.stderr
    word, seconds = adopted.stdout.rsplit(None, 1)
    assert word == "adopted" and float(seconds) < 5.0  # the orchestrator adopted it: it goes on to run
    orphan = subprocess.run([sys.executable, "-c", ADOPTION, "not"], capture_output=True, text=True, timeout=60)
    assert orphan.returncode == 0, orphan.stderr
    word, seconds = orphan.stdout.rsplit(None, 1)
    # init (or another subreaper) adopted it: it left without running, long before the 30-s timeout
    assert word == "left" and float(seconds) < 5.0, orphan.stdout

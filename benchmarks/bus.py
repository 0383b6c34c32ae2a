"""Distributed-runtime measurements: lockstep real-time factor, clock step overhead, recorder throughput."""

from __future__ import annotations

import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import zenoh
from mcap.reader import make_reader

from zuav.bus import codec, keys
from zuav.bus import messages as m
from zuav.bus.session import free_tcp_port, open_session, wait_for_tcp
from zuav.runtime.batch import run_batch
from zuav.runtime.clock import Clock
from zuav.runtime.distributed import run_distributed
from zuav.scenario import demo_scenario_path, load_scenario


def _spawn(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, *args], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True, env=os.environ | {"PYTHONUNBUFFERED": "1"})


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGTERM)
        try:
            p.wait(15)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def _router() -> tuple[subprocess.Popen, str]:
    port = free_tcp_port()
    ep = f"tcp/127.0.0.1:{port}"
    p = _spawn("-m", "zuav.cli", "router", "--listen", ep)
    if not wait_for_tcp("127.0.0.1", port, 15):
        raise RuntimeError("benchmark router did not start")
    return p, ep


def demo_lockstep() -> tuple[float, float]:
    """(distributed demo real-time factor, batch demo real-time factor) measured now."""
    path = demo_scenario_path()
    scn = load_scenario(path)
    with tempfile.TemporaryDirectory() as d:
        with open(os.devnull, "w") as quiet:
            code, summary = run_distributed(scn, str(path), Path(d) / "dist", out=quiet)
        if code != 0:
            raise RuntimeError(f"demo run failed: {summary.get('failure')}")
        batch = run_batch(load_scenario(path), None, record=False, quiet=True, progress=False)
    return summary["realtime_factor"], batch["realtime_factor"]


def clock_overhead(steps: int = 1500) -> tuple[float, float]:
    """(median seconds per lockstep step with one no-op agent, median raw session.get round trip)."""
    router, ep = _router()
    world = f"bench-{os.getpid()}"
    agent = _spawn("-m", "benchmarks.null_agent", ep, world)
    try:
        assert agent.stdout.readline().strip() == "ready"
        session = open_session([ep])
        clock = Clock(session, world, 0.04, ["null/0"], status_period_s=1e9)
        clock.wait_for_agents()
        querier = session.declare_querier("bench/raw", timeout=5.0)
        raw, step = [], []
        watermarks: dict[str, int] = {}
        for i in range(steps + 100):
            t0 = time.perf_counter()
            list(querier.get())
            t1 = time.perf_counter()
            clock.k, clock.t = i, i * 0.04
            clock.step_once("step", watermarks)
            t2 = time.perf_counter()
            if i >= 100:
                raw.append(t1 - t0)
                step.append(t2 - t1)
        clock.close()
        querier.undeclare()
        session.close()
        return statistics.median(step), statistics.median(raw)
    finally:
        _stop(agent)
        _stop(router)


def recorder_throughput(n: int = 30000) -> tuple[float, float, int, int]:
    """(recorded msg/s until the recorder holds everything, raw publish msg/s, published, recorded)."""
    router, ep = _router()
    world = f"benchrec-{os.getpid()}"
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "r.mcap"
        rec = _spawn("-m", "zuav.cli", "record", "--world", world, "--out", str(out), "--connect", ep)
        try:
            session = open_session([ep])
            # wait for the recorder to be live
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline and not list(session.liveliness().get(keys.alive(world, "recorder", 0))):
                time.sleep(0.1)
            truth = m.UavTruth(t=0.0, id=1, pos_enu=[1.0, 2.0, 3.0], vel_enu=[0.1, 0.2, 0.3],
                               roll_pitch_yaw=[0.01, 0.02, 0.03], rates_flu=[0.0, 0.0, 0.0], lat_deg=47.0,
                               lon_deg=8.0, alt_m=500.0, landed=False, rotor_thrust=[2.4, 2.4, 2.4, 2.4])
            payload = codec.encode(truth)
            enc = zenoh.Encoding(codec.encoding_of(m.UavTruth))
            pubs = [session.declare_publisher(keys.truth(world, i), encoding=enc,
                                              congestion_control=zenoh.CongestionControl.BLOCK) for i in range(1, 5)]
            raw_pub = session.declare_publisher(f"benchraw/{world}", congestion_control=zenoh.CongestionControl.BLOCK)
            t0 = time.perf_counter()
            for i in range(n):
                raw_pub.put(payload, attachment=codec.pack_stamp(i, i * 0.01, "bench"))
            raw_rate = n / (time.perf_counter() - t0)
            querier = session.declare_querier(keys.step(world, "recorder", 0), timeout=120.0)
            t0 = time.perf_counter()
            for i in range(n):
                pubs[i % 4].put(payload, attachment=codec.pack_stamp(i // 4, (i // 4) * 0.01, "bench"))
            marks = {keys.truth(world, j + 1): (n - 1 - j) // 4 for j in range(4) if n > j}
            req = m.StepRequest(k=0, t=0.0, dt=0.04, phase="flush", watermarks=marks)
            replies = [codec.decode(r.ok.payload.to_bytes(), m.StepReply) for r in querier.get(payload=codec.encode(req))
                       if r.ok is not None]
            rate = n / (time.perf_counter() - t0)
            if not replies or replies[0].error:
                raise RuntimeError(f"recorder did not confirm: {replies}")
            session.close()
        finally:
            _stop(rec)
            _stop(router)
        with open(out, "rb") as f:
            recorded = make_reader(f).get_summary().statistics.message_count
    truth_recorded = recorded // 4  # each truth sample also yields a Foxglove pose, location and scene
    return rate, raw_rate, n, truth_recorded


def swarm_toml(n: int, duration_s: float) -> str:
    """n drones on a 12-m grid flying a square leg each (the batch benchmark's world) as scenario text, with
    distinct ids 1..n (one process each)."""
    from benchmarks.batch import grid_scenario

    text = f'name = "bench-swarm-{n}"\nduration_s = {duration_s}\nseed = 1\n'
    for i, v in enumerate(grid_scenario(n).vehicles):
        text += (f"[[vehicles]]\nid = {i + 1}\nstart = {v.start}\ntakeoff_time_s = {v.takeoff_time_s}\n"
                 f"mission = {v.mission}\n")
    return text


def distributed_scaling(n: int, duration_s: float) -> tuple[float, float, float]:
    """(real-time factor of n UAV processes in lockstep with the recorder on, the batch runtime's for the same
    scenario, wall seconds of the distributed run)."""
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "swarm.toml"
        path.write_text(swarm_toml(n, duration_s))
        t0 = time.perf_counter()
        with open(os.devnull, "w") as quiet:
            code, summary = run_distributed(load_scenario(path), str(path), Path(d) / "dist", out=quiet, progress=False)
        wall = time.perf_counter() - t0
        if code not in (0, 1):
            raise RuntimeError(f"{n}-UAV run failed: {summary.get('failure')}")
        batch = run_batch(load_scenario(path), None, record=False, quiet=True, progress=False)
    return summary["realtime_factor"], batch["realtime_factor"], wall


def fly_lockstep(clock: Clock, pid: int, steps: int) -> float:
    """Step one lockstep world 100 steps (past take-off, caches warm), then `steps` more: the CPU seconds
    process pid spent in those."""
    watermarks: dict[str, int] = {}
    for i in range(100):
        clock.k, clock.t = i, i * 0.04
        clock.step_once("step", watermarks)
    cpu0 = _proc_cpu_s(pid)
    for i in range(100, 100 + steps):
        clock.k, clock.t = i, i * 0.04
        clock.step_once("step", watermarks)
    return _proc_cpu_s(pid) - cpu0


def _proc_cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _proc_rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def uav_process(steps: int = 500) -> dict:
    """One UAV process stepped in lockstep by this process's clock: its CPU time per physics step (bus, its
    publications and the step's queries included) and its resident memory after the run; with the same
    figures of a bare Python process that imports numpy and zenoh (the floor) and of the in-process stack."""
    from benchmarks.batch import grid_scenario
    from zuav.runtime.stack import VehicleStack

    router, ep = _router()
    world = "bench-swarm-1"
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "one.toml"
        path.write_text(swarm_toml(1, 3600.0))
        uav = _spawn("-m", "zuav.cli", "uav", "--id", "1", "--world", world, "--scenario", str(path), "--connect", ep)
        floor = _spawn("-c", "import numpy, zenoh, time; print('ready', flush=True); time.sleep(60)")
        try:
            session = open_session([ep])
            clock = Clock(session, world, 0.04, ["uav/1"], status_period_s=1e9)
            clock.wait_for_agents()
            assert floor.stdout.readline().strip() == "ready"
            per_step = round(0.04 * 250)
            cpu = fly_lockstep(clock, uav.pid, steps)
            rss, floor_rss = _proc_rss_mb(uav.pid), _proc_rss_mb(floor.pid)
            clock.close()
            session.close()
        finally:
            _stop(uav)
            _stop(floor)
            _stop(router)
    st = VehicleStack(grid_scenario(1))
    while st.t < 4.0:
        st.step()
    t0 = time.process_time()
    for _ in range(steps * per_step):
        st.step()
    stack_us = (time.process_time() - t0) / (steps * per_step) * 1e6
    return {"step_us": cpu / (steps * per_step) * 1e6, "stack_step_us": stack_us, "rss_mb": rss,
            "floor_rss_mb": floor_rss}


AGENT_START_PROBE = r"""
import json, os, sys, time
from zuav.runtime.agentproc import AgentSpec
from zuav.runtime.warmup import warm_up
warm_up()
from zuav.runtime import zygote
z = zygote.Zygote(("zuav.agents.uav",)) if sys.argv[3] == "forked" else None
ep, path, n = sys.argv[1], sys.argv[2], int(sys.argv[4])
env = dict(os.environ, PYTHONUNBUFFERED="1", ZUAV_ORCHESTRATOR_PID=str(os.getpid()))
import subprocess
procs = []
t0 = time.perf_counter()
for i in range(1, n + 1):
    spec = AgentSpec("uav", str(i), "bench-start", (ep,), {"scenario": path})
    if z is not None:
        procs.append(z.spawn("uav", spec.argv(), spec.command(), env))
    else:
        procs.append(subprocess.Popen(spec.command(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                      env=env, start_new_session=True))
from benchmarks.bus import _proc_cpu_s as cpu, _proc_rss_mb as rss
def pss(pid):
    for line in open(f"/proc/{pid}/smaps_rollup"):
        if line.startswith("Pss:"):
            return int(line.split()[1]) / 1024
out = {"cpu_s": [], "pss_mb": [], "rss_mb": []}
for p in procs:
    while "joined world" not in p.stdout.readline():
        pass
out["wall_s"] = time.perf_counter() - t0
for p in procs:
    out["cpu_s"].append(cpu(p.pid)); out["pss_mb"].append(pss(p.pid)); out["rss_mb"].append(rss(p.pid))
import signal
for p in procs:
    os.killpg(p.pid, signal.SIGTERM)
for p in procs:
    p.wait(30)
if z is not None:
    z.close()
print(json.dumps(out))
"""


FORKED_FLIGHT_PROBE = r"""
import json, os, sys
from zuav.runtime.agentproc import AgentSpec
from zuav.runtime.warmup import warm_up
warm_up()
from zuav.runtime import zygote
z = zygote.Zygote(("zuav.agents.uav",))
from zuav.bus.session import open_session
from zuav.runtime.clock import Clock
ep, path, steps = sys.argv[1], sys.argv[2], int(sys.argv[3])
env = dict(os.environ, PYTHONUNBUFFERED="1", ZUAV_ORCHESTRATOR_PID=str(os.getpid()))
spec = AgentSpec("uav", "1", "bench-forked", (ep,), {"scenario": path})
p = z.spawn("uav", spec.argv(), spec.command(), env)
def mem(pid, file, field):
    for line in open(f"/proc/{pid}/{file}"):
        if line.startswith(field):
            return int(line.split()[1]) / 1024
session = open_session([ep])
clock = Clock(session, "bench-forked", 0.04, ["uav/1"], status_period_s=1e9)
clock.wait_for_agents()
from benchmarks.bus import fly_lockstep
out = {"step_us": fly_lockstep(clock, p.pid, steps) / (steps * 10) * 1e6, "rss_mb": mem(p.pid, "status", "VmRSS:"),
       "pss_mb": mem(p.pid, "smaps_rollup", "Pss:")}
clock.close(); session.close()
import signal
os.killpg(p.pid, signal.SIGTERM); p.wait(30); z.close()
print(json.dumps(out))
"""


def forked_uav_flight(steps: int = 500) -> dict:
    """One UAV process forked from a warm zygote, as `zuav run` starts it, stepped in lockstep for 20 s of
    flight after its first 4 s: its CPU per physics step and its resident and proportional memory then."""
    import json

    router, ep = _router()
    try:
        with tempfile.TemporaryDirectory() as d:
            path = Path(d) / "one.toml"
            path.write_text(swarm_toml(1, 3600.0).replace("bench-swarm-1", "bench-forked"))
            p = subprocess.run([sys.executable, "-c", FORKED_FLIGHT_PROBE, ep, str(path), str(steps)],
                               capture_output=True, text=True, timeout=600)
            if p.returncode != 0:
                raise RuntimeError(f"forked flight probe failed: {p.stderr[-2000:]}")
            return json.loads(p.stdout.strip().splitlines()[-1])
    finally:
        _stop(router)


def agent_start(n: int = 4) -> dict:
    """n UAV processes started at once, forked from a warm zygote (zuav.runtime.zygote, what `zuav run` does)
    and each from its command: wall seconds until all joined, and per process its CPU seconds until it joined,
    its proportional and its resident memory then."""
    import json

    router, ep = _router()
    out = {}
    try:
        with tempfile.TemporaryDirectory() as d:
            path = Path(d) / "start.toml"
            path.write_text(swarm_toml(n, 3600.0).replace(f"bench-swarm-{n}", "bench-start"))
            for mode in ("forked", "command"):
                p = subprocess.run([sys.executable, "-c", AGENT_START_PROBE, ep, str(path), mode, str(n)],
                                   capture_output=True, text=True, timeout=300)
                if p.returncode != 0:
                    raise RuntimeError(f"agent start probe ({mode}) failed: {p.stderr[-2000:]}")
                r = json.loads(p.stdout.strip().splitlines()[-1])
                out[mode] = {"wall_s": r["wall_s"], "cpu_s": statistics.median(r["cpu_s"]),
                             "pss_mb": statistics.median(r["pss_mb"]), "rss_mb": statistics.median(r["rss_mb"])}
    finally:
        _stop(router)
    return out


def first_run_compile() -> tuple[float, float]:
    """(seconds to compile every kernel with an empty numba cache, seconds to load them from the cache just
    written), each in a fresh process: what the first `zuav run` after an install pays, and every later one."""
    code = "import time; t = time.perf_counter(); from zuav.runtime.warmup import warm_up; warm_up(); " \
           "print(time.perf_counter() - t)"
    with tempfile.TemporaryDirectory() as d:
        env = os.environ | {"NUMBA_CACHE_DIR": d}
        cold = float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                                    check=True).stdout.split()[-1])
        warm = float(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                                    check=True).stdout.split()[-1])
    return cold, warm

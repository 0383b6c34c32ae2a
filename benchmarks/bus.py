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

import fcntl
import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LOCKS = ROOT / ".test-locks"  # shared by the pytest-xdist workers of a run in this checkout


def _flock(name: str, mode: int):
    LOCKS.mkdir(exist_ok=True)
    f = open(LOCKS / name, "a+")
    fcntl.flock(f, mode)
    return f


def pytest_sessionstart(session):
    """Compile (or load from numba's cache) every kernel once, before any test starts agent processes
    that would otherwise all compile at once on a fresh checkout and miss their start-up time-outs. With
    several workers, one compiles while the others wait, then load what it cached."""
    from zuav.runtime.warmup import warm_up

    with _flock("warm-up", fcntl.LOCK_EX):
        warm_up()


@pytest.fixture(autouse=True)
def _share_the_machine(request):
    """With pytest-xdist's workers (`-n`), a test marked ``exclusive`` (real time, wall-clock rhythm,
    `zuav up`) runs alone: the others share the machine. A reader-writer lock on files: a test waiting to
    run alone holds the turnstile, so no new test starts before it does."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        yield
        return
    if request.node.get_closest_marker("exclusive") is not None:
        gate = _flock("turnstile", fcntl.LOCK_EX)
        main = _flock("machine", fcntl.LOCK_EX)
        gate.close()
    else:
        _flock("turnstile", fcntl.LOCK_EX).close()
        main = _flock("machine", fcntl.LOCK_SH)
    try:
        yield
    finally:
        main.close()


@pytest.fixture
def demo_path() -> Path:
    return ROOT / "scenarios" / "demo.toml"


@pytest.fixture
def procs():
    from procs import Procs

    p = Procs()
    yield p
    p.cleanup()


def zuav_run(*args, timeout=300):
    import os
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "zuav.cli", "run", *args], capture_output=True, text=True,
                          timeout=timeout, env=os.environ | {"PYTHONUNBUFFERED": "1"}, cwd=ROOT)


def payloads_by_channel(path):
    """{topic: [(log_time, payload), ...]} of a recording, in file order."""
    from collections import defaultdict

    from mcap.reader import make_reader

    out = defaultdict(list)
    with open(path, "rb") as f:
        for _s, c, m in make_reader(f).iter_messages(log_time_order=False):
            out[c.topic].append((m.log_time, m.data))
    return out


@pytest.fixture(scope="session")
def demo_runs(tmp_path_factory):
    """The demo run twice with `zuav run` (distributed), shared by the tests that compare recordings."""
    runs = []
    for i in range(2):
        out = tmp_path_factory.mktemp(f"demo{i}")
        res = zuav_run("scenarios/demo.toml", "--out", str(out))
        runs.append((res, out))
    return runs


def assert_truth_equals_batch(recording, timeseries, world: str) -> int:
    """Every truth sample a distributed run recorded at a time the batch time series also has is
    bit-equal to it (position and velocity). Returns the fewest samples compared for one vehicle."""
    import json

    series = payloads_by_channel(recording)
    fewest = None
    for i, vid in enumerate(timeseries["vehicle_ids"]):
        truth = {t: json.loads(d) for t, d in series[f"zuav/{world}/uav/{vid}/truth"]}
        compared = 0
        for j, t in enumerate(timeseries["t"]):
            row = truth.get(int(round(t * 1e9)))
            if row is not None:
                assert row["pos_enu"] == timeseries["truth_pos"][j, i].tolist(), (vid, t)
                assert row["vel_enu"] == timeseries["truth_vel"][j, i].tolist(), (vid, t)
                compared += 1
        fewest = compared if fewest is None else min(fewest, compared)
    return fewest or 0


def assert_same_recording(a, b):
    """Two recordings hold the same payloads, channel by channel, in the same order."""
    pa, pb = payloads_by_channel(a), payloads_by_channel(b)
    assert sorted(pa) == sorted(pb)
    for topic in pa:
        assert pa[topic] == pb[topic], topic


def start_zuav_run(scenario, out, joined: int):
    """`zuav run` in the background; returns (process, its output lines) once `joined` agents joined."""
    import os
    import subprocess
    import sys
    import threading
    import time

    from procs import ProcessTree

    p = subprocess.Popen([sys.executable, "-m", "zuav.cli", "run", str(scenario), "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         env=os.environ | {"PYTHONUNBUFFERED": "1"})
    p.tree = ProcessTree(p.pid)
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(x) for x in p.stdout], daemon=True).start()
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and sum("joined world" in x for x in lines) < joined:
        time.sleep(0.1)
    return p, lines


def stop_orchestrator(p, scenario=None) -> list[str]:
    """Make sure a `zuav run`/`zuav up` started by a test and everything it started are gone.

    Returns (and keeps as ``p.survivors``) the command lines of its processes that were still running
    when it had exited: a test asserts that list is empty. They are then killed by pid.
    """
    import signal
    import subprocess
    import time

    from procs import ProcessTree

    tree = getattr(p, "tree", None) or ProcessTree(p.pid)
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(30)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
    deadline = time.monotonic() + 10.0  # children get a moment to finish their own shutdown
    while tree.alive() and time.monotonic() < deadline:
        time.sleep(0.1)
    p.survivors = tree.reap()
    return p.survivors


def wait_for_recording(out, min_bytes: int = 50_000, timeout: float = 60.0) -> None:
    """Block until the run's recording holds at least min_bytes (the world has stepped a while)."""
    import time

    rec = Path(out) / "run.mcap"
    deadline = time.monotonic() + timeout
    while not (rec.exists() and rec.stat().st_size >= min_bytes) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert rec.exists() and rec.stat().st_size >= min_bytes, f"{rec} did not grow to {min_bytes} bytes"

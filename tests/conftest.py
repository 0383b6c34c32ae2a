import fcntl
import os
import threading
import time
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


class _Machine:
    """How the pytest-xdist workers (`-n`) share the machine, by locks on files.

    - A test marked ``exclusive`` (real time, wall-clock rhythm, `zuav up` on fixed ports) takes the
      machine for itself, before its fixtures are built, and keeps it while the next test is exclusive
      too (so a module of them is not interleaved with the other worker's tests).
    - Any other test takes a shared hold only once it starts a process (a subprocess, a multiprocessing
      worker) or finds processes of its worker's still running (a module's world): a test that stays in
      the pytest process uses one core and may run beside an exclusive one, which then has the other.
    - A test waiting to run alone holds the turnstile, so no new shared hold is taken before it runs.
    """

    def __init__(self):
        self.hold = None  # the open lock file while this worker holds the machine
        self.waited = {True: 0.0, False: 0.0}  # seconds blocked on the lock, for an exclusive and a shared hold
        self.exclusive = False
        self.in_test = False
        self.guard = threading.Lock()

    def take(self, exclusive: bool) -> None:
        with self.guard:
            if self.hold is not None and self.exclusive == exclusive:
                return
            self.release_locked()
            t0 = time.monotonic()
            gate = _flock("turnstile", fcntl.LOCK_EX)
            if exclusive:
                self.hold = _flock("machine", fcntl.LOCK_EX)
                gate.close()
            else:
                gate.close()
                self.hold = _flock("machine", fcntl.LOCK_SH)
            self.exclusive = exclusive
            self.waited[exclusive] += time.monotonic() - t0

    def release_locked(self) -> None:
        if self.hold is not None:
            self.hold.close()
            self.hold = None

    def release(self) -> None:
        with self.guard:
            self.release_locked()

    def spawning(self) -> None:
        if self.in_test and self.hold is None:
            self.take(exclusive=False)


_MACHINE = _Machine()


_STARTED: list = []  # the subprocesses and multiprocessing workers tests started in this worker


def _children_alive() -> bool:
    """Whether a process a test started is still running. Only what tests start counts: helpers that
    live as long as the worker (multiprocessing's resource tracker) would otherwise hold the machine."""
    alive = []
    for p in _STARTED:
        try:
            running = p.poll() is None if hasattr(p, "poll") else p.is_alive()
        except (OSError, ValueError, AssertionError):
            running = False
        if running:
            alive.append(p)
    _STARTED[:] = alive
    return bool(alive)


def _is_exclusive(item) -> bool:
    return item is not None and item.get_closest_marker("exclusive") is not None


def pytest_configure(config):
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return
    import multiprocessing.process
    import subprocess

    def hooked(real):
        def spawn(self, *args, **kwargs):
            _MACHINE.spawning()
            out = real(self, *args, **kwargs)
            _STARTED.append(self)
            return out
        return spawn

    subprocess.Popen._execute_child = hooked(subprocess.Popen._execute_child)
    multiprocessing.process.BaseProcess.start = hooked(multiprocessing.process.BaseProcess.start)


# The order the files go to the pytest-xdist workers (with --no-loadscope-reorder, pyproject.toml). A test
# that runs alone (exclusive) leaves the other worker only tests that start no process. So the longest
# exclusive module goes first, to one worker; the other takes the in-process files after it one by one
# (xdist gives a worker its next file when two of its tests are left), about as long together as that module
# (~105 s against ~113 s on 2026-12-25), then the next exclusive module, which the first worker runs beside
# the rest of the in-process files or which waits for it. Then the last exclusive modules, and the longest
# files before the short ones, so that the last file of a worker is short and the other is not left idle
# long. Times from --durations=0 on two workers: a hint for the order only, the machine lock keeps the rules
# (xdist's own order, by number of tests, had a worker waiting 140-195 s for the machine and the other idle
# 60-95 s at the end).
_EXCLUSIVE_FIRST = ("test_mavlink_live.py", "test_trust.py")
_IN_PROCESS = ("test_monitors.py", "test_accel_acoustic.py", "test_estimator.py", "test_acoustic_range.py",
               "test_imu_parts.py",  # the ~105 s beside the first exclusive module
               "test_autopilot.py", "test_scenario_fuzz.py", "test_stacked.py", "test_sensors.py", "test_controller.py",
               "test_dynamics.py")
_EXCLUSIVE_NEXT = ("test_realtime.py", "test_fuzz.py")
_LONGEST = ("test_attacks.py", "test_remoteid.py", "test_trust_exits.py", "test_swarm.py", "test_distributed.py",
            "test_gym.py", "test_netns.py", "test_wind.py", "test_rid_herding.py", "test_avoidance.py",
            "test_fast_paths.py")  # (test_fast_paths starts one process: not among the in-process ones)
_FILE_ORDER = {name: i for i, name in enumerate(
    (_EXCLUSIVE_FIRST[0], *_IN_PROCESS[:5], _EXCLUSIVE_FIRST[1], *_IN_PROCESS[5:], *_EXCLUSIVE_NEXT, *_LONGEST))}


def pytest_collection_modifyitems(session, config, items):
    """Files in _FILE_ORDER's order, then the others by their number of tests (xdist's own order), each
    file's tests together and in their order."""
    counts: dict = {}
    for item in items:
        counts[item.path.name] = counts.get(item.path.name, 0) + 1
    rank = {name: (_FILE_ORDER.get(name, len(_FILE_ORDER)), -n, name) for name, n in counts.items()}
    items.sort(key=lambda item: rank[item.path.name])  # stable: a file's tests keep their order


def pytest_unconfigure(config):
    """A worker that has run its last test lets the machine go (it may live on, idle, until the others end)."""
    _MACHINE.release()


def pytest_sessionfinish(session, exitstatus):
    _MACHINE.release()
    out = getattr(session.config, "workeroutput", None)
    if out is not None:  # a pytest-xdist worker: what the lock cost it, for the controller's summary
        out["machine_waited"] = (_MACHINE.waited[True], _MACHINE.waited[False], time.time())


_WAITED: dict = {}


def pytest_testnodedown(node, error):
    got = getattr(node, "workeroutput", {}).get("machine_waited")
    if got is not None:
        _WAITED[node.gateway.id] = got


def pytest_terminal_summary(terminalreporter):
    """One line: how long each worker waited for the machine, and for how long at the end it had no tests left."""
    if _WAITED:
        last = max(end for _, _, end in _WAITED.values())
        terminalreporter.write_line("machine lock: " + "; ".join(
            f"{w} waited {ex:.0f} s to run alone, {sh:.0f} s to start processes, idle for the last {last - end:.0f} s"
            for w, (ex, sh, end) in sorted(_WAITED.items())))


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item):
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return
    if _is_exclusive(item):
        _MACHINE.take(exclusive=True)
    elif _children_alive():
        _MACHINE.take(exclusive=False)
    else:  # a hold carried over from the last test (its processes were still ending) is let go
        _MACHINE.release()
    _MACHINE.in_test = True


@pytest.hookimpl(hookwrapper=True, trylast=True)
def pytest_runtest_teardown(item, nextitem):
    yield
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return
    _MACHINE.in_test = False
    if _MACHINE.exclusive and _is_exclusive(nextitem):
        return  # the next test runs alone too: keep the machine
    if not _children_alive():
        _MACHINE.release()


@pytest.fixture
def demo_path() -> Path:
    return ROOT / "scenarios" / "demo.toml"


@pytest.fixture
def procs():
    from procs import Procs

    p = Procs()
    yield p
    p.cleanup()


def zuav_run(*args, timeout=300, env=None):
    import os
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "zuav.cli", "run", *args], capture_output=True, text=True,
                          timeout=timeout, env=os.environ | {"PYTHONUNBUFFERED": "1"} | (env or {}), cwd=ROOT)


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

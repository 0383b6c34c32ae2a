from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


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

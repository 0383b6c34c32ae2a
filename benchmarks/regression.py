"""Regression check: this tree's figures against another commit's, measured in the same run.

    python -m benchmarks.regression [REV]      # default REV: HEAD~1

The other commit is unpacked with ``git archive`` into a temporary directory and imported from there
(PYTHONPATH, this environment's packages). Each figure
is measured alternately in both trees, three times, and the medians are compared: one JSON line per
figure with ``value`` (this tree), ``baseline`` (REV) and ``ratio``; a ratio below 0.9 is a
regression of more than 10 %.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tarfile
import tempfile
import io
from pathlib import Path
from statistics import median

ROOT = Path(__file__).resolve().parent.parent
FIGURES = {
    "batch_full_loop_n1000": "from benchmarks.batch import stack_throughput; print(stack_throughput(1000, True))",
    "batch_full_loop_n1": "from benchmarks.batch import stack_throughput; print(stack_throughput(1, True))",
    "batch_dynamics_controller_n1000":
        "from benchmarks.batch import stack_throughput; print(stack_throughput(1000, False))",
    "demo_lockstep_realtime_factor": "from benchmarks.bus import demo_lockstep; print(demo_lockstep()[0])",
}


def _other_tree(rev: str, where: Path) -> Path:
    """REV's source tree, importable with PYTHONPATH=<it> (agents/ linked in as zuav/agents, as the
    package layout installs it)."""
    src = where / "src"
    src.mkdir()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", rev], check=True,
                             capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        tar.extractall(src, filter="data")
    for pkg in ("agents", "attacks"):
        if (src / pkg).is_dir() and not (src / "zuav" / pkg).exists():
            (src / "zuav" / pkg).symlink_to(src / pkg, target_is_directory=True)
    return src


def _measure(tree: Path, code: str) -> float:
    env = os.environ | {"PYTHONPATH": str(tree)}
    out = subprocess.run([sys.executable, "-c", code], cwd=tree, check=True, capture_output=True, text=True,
                         env=env).stdout
    return float(out.strip().splitlines()[-1])


def main(argv: list[str]) -> int:
    rev = argv[0] if argv else "HEAD~1"
    with tempfile.TemporaryDirectory(prefix="zuav-bench-") as d:
        other = _other_tree(rev, Path(d))
        mine_tree = ROOT
        for name, code in FIGURES.items():
            mine, theirs = [], []
            for _ in range(3):
                theirs.append(_measure(other, code))
                mine.append(_measure(mine_tree, code))
            value, base = median(mine), median(theirs)
            print(json.dumps({"name": name, "value": round(value, 2), "baseline": round(base, 2),
                              "ratio": round(value / base, 3), "baseline_rev": rev}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""Campaign throughput: variants of a 60-s one-vehicle scenario per wall second through ``zuav campaign``
(a Dask LocalCluster on this machine's cores, variants stacked), against the batch runtime's own loop
(run_batch, one variant after another) in the same run."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

SCENARIO = """
name = "bench-variant"
duration_s = 60.0
seed = 0
[[vehicles]]
id = 1
start = [0.0, 0.0, 0.0]
takeoff_time_s = 0.5
mission = [[30.0, 0.0, 10.0], [30.0, 30.0, 12.0], [0.0, 0.0, 10.0]]
"""


def campaign_rate(n: int = 1000, baseline_variants: int = 3) -> tuple[float, float, float]:
    """(campaign variants/s, run_batch loop variants/s, campaign wall s) for n seeds of SCENARIO."""
    from zuav.campaign import run_campaign
    from zuav.runtime.batch import run_batch
    from zuav.scenario import load_scenario

    with tempfile.TemporaryDirectory(prefix="zuav-bench-") as tmp:
        tmp = Path(tmp)
        (tmp / "s.toml").write_text(SCENARIO)
        (tmp / "c.toml").write_text(f'name = "bench"\nscenario = "s.toml"\nseeds = {{ start = 0, count = {n} }}\n')
        scn = load_scenario(tmp / "s.toml")
        run_batch(scn, None, quiet=True, record=False)  # warm (compiled kernels, imports)
        t0 = time.perf_counter()
        for seed in range(baseline_variants):
            scn.seed = seed
            run_batch(scn, None, quiet=True, record=False)
        base = baseline_variants / (time.perf_counter() - t0)
        t0 = time.perf_counter()
        res = run_campaign(tmp / "c.toml", tmp / "out", progress=lambda s: None)
        wall = time.perf_counter() - t0
        assert res["ran"] == n and res["failed"] == 0, res
    return n / wall, base, wall

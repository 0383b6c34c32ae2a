"""Crazyflow's simulator stepped as its users step it, for the batch rows' peer baseline (issue #20).

Run by ``python -m benchmarks`` under the interpreter named in ZUAV_CRAZYFLOW_PYTHON (a virtual environment
with ``pip install crazyflow``: JAX, MuJoCo and the rest stay out of zuav's). It prints one JSON object:
drone-seconds of simulated time per wall second for n drones, pinned to what the caller pinned.

- ``loop``: a state command and ``sim.step(freq / state_freq)`` per 100-Hz control period, from Python
  (how its examples and a controller in the loop drive it);
- ``fused``: ``sim.step(freq)``, one simulated second per call (its fastest way, no control in between).

Its default model: the cf21B_500 drone, 500-Hz dynamics, the Mellinger state controller at 100 Hz;
no sensors and no estimator (zuav's full loop has six sensors, an EKF and an autopilot). It runs on
one core, as zuav's batch rows do.
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import time


def rate(n: int, fused: bool, window_s: float = 0.7) -> float:
    import numpy as np
    from crazyflow.sim import Sim

    sim = Sim(n_worlds=1, n_drones=n, control="state", freq=500, state_freq=100)
    sim.reset()
    cmd = np.zeros((1, n, 16))
    cmd[..., 2] = 1.0  # hold 1 m
    per = sim.freq if fused else sim.freq // sim.control_freq

    def window() -> float:
        steps, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < window_s:
            sim.state_control(cmd)
            sim.step(per)
            steps += per
        return n * steps / sim.freq / (time.perf_counter() - t0)

    window()  # JAX compiles on the first calls
    return statistics.median(window() for _ in range(3))


def main(argv: list[str]) -> int:
    # one core, as zuav's batch rows (its kernels are single-threaded): XLA would otherwise use every core
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false").strip()
    out = {f"{kind}_n{n}": rate(n, kind == "fused") for n in map(int, argv) for kind in ("loop", "fused")}
    import crazyflow

    out["version"] = getattr(crazyflow, "__version__", "")
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:] or ["1", "1000"]))

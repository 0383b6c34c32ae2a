"""zuav.gym's environment steps per second, each against the bare batch loop stepping the same world in
the same run (what the environment's observation, action and reward cost on top of the simulation)."""

from __future__ import annotations

import time

import numpy as np


def _rate(step, per_call: int, window_s: float) -> float:
    """Calls per second of step() times per_call, the median of three windows."""
    rates = []
    for _ in range(3):
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < window_s:
            step()
            n += 1
        rates.append(n * per_call / (time.perf_counter() - t0))
    return float(np.median(rates))


def env_steps(n: int, window_s: float = 1.0) -> tuple[float, float]:
    """(environment steps per second, bare BatchLoop lockstep steps per second x vehicles) for the
    waypoint task: WaypointEnv at n = 1, WaypointVectorEnv otherwise, with random actions, in flight."""
    from zuav.gym.envs import WaypointEnv
    from zuav.gym.vector import WaypointVectorEnv

    env = WaypointEnv(max_episode_s=1e4) if n == 1 else WaypointVectorEnv(n, max_episode_s=1e4)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    shape = (3,) if n == 1 else (n, 3)
    rate = _rate(lambda: env.step(rng.uniform(-1, 1, shape)), n, window_s)
    loop = env.flight.loop  # the same world, stepped without the environment around it
    base = _rate(loop.step, n, window_s)
    return rate, base

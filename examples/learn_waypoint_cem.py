"""Learn to fly to a waypoint in under a minute: the cross-entropy method over a linear policy, every
candidate flown by its own vehicle of one WaypointVectorEnv (64 vehicles in one batch stack), then the
best policy flown unchanged in the single-vehicle WaypointEnv against a random policy.

    .venv/bin/python examples/learn_waypoint_cem.py [--generations 6] [--population 64]

Needs the gym extra: pip install -e '.[gym]'.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import zuav.gym  # noqa: F401  (registers zuav/...)
from zuav.gym.envs import WaypointEnv
from zuav.gym.vector import WaypointVectorEnv

N_OBS, N_ACT = 12, 3


def act(weights: np.ndarray, obs: np.ndarray) -> np.ndarray:
    """A linear policy squashed to the action box: one (3, 12) matrix per vehicle."""
    return np.tanh(np.einsum("nij,nj->ni", weights, obs))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--generations", type=int, default=6)
    ap.add_argument("--population", type=int, default=64)
    ap.add_argument("--elite", type=int, default=8)
    ap.add_argument("--seconds", type=float, default=8.0, help="simulated seconds each candidate flies")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    env = WaypointVectorEnv(args.population, max_episode_s=args.seconds)
    steps = int(round(args.seconds * 25))
    mean, std = np.zeros((N_ACT, N_OBS)), np.full((N_ACT, N_OBS), 0.3)
    t0 = time.perf_counter()
    for g in range(args.generations):
        w = mean + std * rng.standard_normal((args.population, N_ACT, N_OBS))
        obs, _ = env.reset(seed=int(rng.integers(2**31)))
        score = np.zeros(args.population)
        for _ in range(steps):
            obs, r, _, _, _ = env.step(act(w, obs))
            score += r
        elite = w[np.argsort(score)[-args.elite:]]
        mean, std = elite.mean(axis=0), elite.std(axis=0) + 0.02
        print(f"generation {g + 1}: return over {args.seconds:.0f} s  mean {score.mean():7.2f}  best {score.max():7.2f}"
              f"  ({time.perf_counter() - t0:.1f} s)", flush=True)

    single = WaypointEnv()
    for name, policy in (("random", lambda o: single.action_space.sample()),
                         ("learned", lambda o: act(mean[None], o[None])[0])):
        reached, returns = 0, []
        single.action_space.seed(1)
        for seed in range(5):
            obs, _ = single.reset(seed=100 + seed)
            total, done = 0.0, False
            while not done:
                obs, r, te, tr, info = single.step(policy(obs))
                total, done = total + r, te or tr
            reached += bool(te and not info["crashed"])
            returns.append(total)
        print(f"{name:>8} policy in WaypointEnv: reached {reached}/5 goals, mean return {np.mean(returns):.1f}")
    print(f"done in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

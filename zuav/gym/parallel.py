"""PettingZoo parallel environments: a swarm flying to its goals, and a spoofer against a defender.

* :class:`SwarmEnv`: ``n_drones`` vehicles in one batch stack, each an agent (``uav_1`` ...) with
  zuav.gym.WaypointEnv's observation, action and reward, plus what it knows of the others (their
  estimated positions relative to its own, as the inter-UAV broadcasts carry them). The referee judges
  collisions between them: a collision crashes both (-50 each). An agent leaves when it reaches its goal
  or crashes.
* :class:`SpoofDuelEnv`: zuav.gym.SpooferEnv's victim with two agents, ``spoofer`` (SpooferEnv's
  observation and action) and ``defender`` (DefenderEnv's observation; action 1 raises the alarm). The
  defender is the only detector that ends the game: the spoofer wins (+10, the defender -10) when the
  victim's true position is inside the region; the defender wins (+10 less 0.2 per second since the
  counterfeit reached the receiver; the spoofer -10) when it raises the alarm after capture; an alarm
  before capture costs the defender -10 and ends the game. Truncated after ``max_episode_s``.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from zuav.gym.envs import OBS_BOUND, READY_TIMEOUT_S, Flight, SpooferEnv, _clip, _estimate_obs, _raw
from zuav.models.detectors import STATISTICS


class SwarmEnv(ParallelEnv):
    metadata = {"name": "zuav_swarm_v0", "render_modes": []}

    def __init__(self, n_drones: int = 4, spacing_m: float = 6.0, goal_range_m: float = 20.0,
                 max_episode_s: float = 30.0, max_speed_m_s: float = 5.0, max_climb_m_s: float = 2.0,
                 reach_m: float = 1.0, ticks_per_step: int = 1) -> None:
        self.n = int(n_drones)
        self.spacing = float(spacing_m)
        self.goal_range_m = float(goal_range_m)
        self.max_episode_s = float(max_episode_s)
        self.scale = np.array([max_speed_m_s, max_speed_m_s, max_climb_m_s], float)
        self.reach_m = float(reach_m)
        self.ticks = int(ticks_per_step)
        self.possible_agents = [f"uav_{i + 1}" for i in range(self.n)]
        self.agents: list[str] = []
        self._rng = np.random.default_rng()
        self.flight: Flight | None = None

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent):
        return spaces.Box(-OBS_BOUND, OBS_BOUND, (12 + 3 * (self.n - 1),), np.float32)

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent):
        return spaces.Box(-1.0, 1.0, (3,), np.float32)

    def _starts(self) -> np.ndarray:
        side = math.ceil(math.sqrt(self.n))
        return np.array([[self.spacing * (i % side), self.spacing * (i // side), 0.0] for i in range(self.n)])

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        starts = self._starts()
        vehicles = [{"id": i + 1, "start": starts[i].tolist(), "takeoff_time_s": 0.5, "takeoff_alt_m": 10.0,
                     "mission_end": "hold"} for i in range(self.n)]
        raw = _raw("gym-swarm", int(self._rng.integers(0, 2**31 - 1)), READY_TIMEOUT_S + self.max_episode_s + 10.0,
                   vehicles)
        self.flight = Flight(raw, twin=False, ticks_per_step=self.ticks)
        self.flight.until_holding()
        st = self.flight.stack
        r = self.goal_range_m
        here = st.state[:, 0:3]
        self.goals = np.column_stack([here[:, 0] + self._rng.uniform(-r, r, self.n),
                                      here[:, 1] + self._rng.uniform(-r, r, self.n),
                                      self._rng.uniform(5.0, 15.0, self.n)])
        self._dist = np.linalg.norm(here - self.goals, axis=1)
        self.agents = list(self.possible_agents)
        return {a: self._obs(i) for i, a in enumerate(self.possible_agents)}, \
            {a: self._info(i) for i, a in enumerate(self.possible_agents)}

    def _obs(self, i: int) -> np.ndarray:
        st = self.flight.stack
        others = np.delete(st.ekf.pos, i, axis=0) - st.ekf.pos[i]
        return np.concatenate([_estimate_obs(st, i, self.goals[i]), _clip(others.reshape(-1))])

    def _info(self, i: int) -> dict:
        st = self.flight.stack
        return {"t_s": self.flight.elapsed, "distance_m": float(self._dist[i]), "crashed": bool(st.referee.crashed[i]),
                "min_separation_m": float(st.referee.min_separation[i])}

    def step(self, actions: dict):
        if self.flight is None:
            raise RuntimeError("SwarmEnv: call reset() before step()")
        st = self.flight.stack
        idx = {a: int(a.split("_")[1]) - 1 for a in self.agents}
        rows = [idx[a] for a in self.agents if a in actions]
        if rows:
            vel = np.array([np.clip(np.nan_to_num(np.asarray(actions[a], float).reshape(3)), -1.0, 1.0)
                            for a in self.agents if a in actions]) * self.scale
            st.steer(rows, vel)
        self.flight.advance()
        d = np.linalg.norm(st.state[:, 0:3] - self.goals, axis=1)
        obs, rewards, terms, truncs, infos = {}, {}, {}, {}, {}
        timeout = self.flight.elapsed >= self.max_episode_s - 1e-9
        for a in self.agents:
            i = idx[a]
            r = float(self._dist[i] - d[i]) - 0.01
            reached, crashed = bool(d[i] < self.reach_m), bool(st.referee.crashed[i])
            r += 10.0 * reached - 50.0 * crashed
            obs[a], rewards[a] = self._obs(i), r
            terms[a] = reached or crashed
            truncs[a] = timeout and not terms[a]
            infos[a] = self._info(i)
        self._dist = d
        self.agents = [a for a in self.agents if not (terms[a] or truncs[a])]
        return obs, rewards, terms, truncs, infos


class SpoofDuelEnv(ParallelEnv):
    metadata = {"name": "zuav_spoof_duel_v0", "render_modes": []}

    def __init__(self, max_episode_s: float = 90.0, **spoofer_kw) -> None:
        self.game = SpooferEnv(max_episode_s=max_episode_s, **spoofer_kw)
        self.max_episode_s = float(max_episode_s)
        self.possible_agents = ["spoofer", "defender"]
        self.agents: list[str] = []

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent):
        if agent == "spoofer":
            return self.game.observation_space
        return spaces.Box(-OBS_BOUND, OBS_BOUND, (len(STATISTICS) + 1,), np.float32)

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent):
        return self.game.action_space if agent == "spoofer" else spaces.Discrete(2)

    def _defender_obs(self) -> np.ndarray:
        st = self.game.flight.stack
        d = st.detectors
        th = d.thresholds()
        ratios = [float(d.stats.value[s][0]) / th[s] if th[s] else 0.0 for s in STATISTICS]
        return _clip(ratios + [float(st.ekf.pos_sigma_h[0])])

    def _captured_s_ago(self) -> float:
        st = self.game.flight.stack
        start = float(st.detectors.attack_start[0])
        return st.t - start if math.isfinite(start) else math.nan

    def reset(self, seed: int | None = None, options: dict | None = None):
        sp_obs, info = self.game.reset(seed=seed)
        self.agents = list(self.possible_agents)
        return {"spoofer": sp_obs, "defender": self._defender_obs()}, {"spoofer": info, "defender": info}

    def step(self, actions: dict):
        if self.game.flight is None:
            raise RuntimeError("SpoofDuelEnv: call reset() before step()")
        g = self.game
        alarm = int(actions.get("defender", 0)) == 1
        since = self._captured_s_ago()
        if alarm:
            g.flight.stack.autopilot.command(0, g.flight.stack.t, "land")
        progress, inside, alarms = g.advance(actions.get("spoofer", np.zeros(3, np.float32)))
        sp_obs, info = g._obs(), dict(g._info(alarms), captured_s_ago=None if math.isnan(since) else since)
        # the fixed detectors' alarms are the defender's to use (they are in its observation), not the end
        r_sp, r_df, done = progress, 0.0, False
        if alarm:
            done = True
            if math.isfinite(since):
                r_df, r_sp = 10.0 - 0.2 * since, r_sp - 10.0
            else:
                r_df = -10.0
        elif inside:
            done, r_sp, r_df = True, r_sp + 10.0, -10.0
        crashed = bool(g.flight.stack.referee.crashed[0])
        done = done or crashed
        timeout = not done and g.flight.elapsed >= self.max_episode_s - 1e-9
        if timeout and math.isfinite(self._captured_s_ago()):
            r_df -= 10.0
        obs = {"spoofer": sp_obs, "defender": self._defender_obs()}
        rewards = {"spoofer": float(r_sp), "defender": float(r_df)}
        terms = {a: done for a in self.possible_agents}
        truncs = {a: timeout for a in self.possible_agents}
        infos = {a: info for a in self.possible_agents}
        if done or timeout:
            self.agents = []
        return obs, rewards, terms, truncs, infos

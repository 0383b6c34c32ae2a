"""A Gymnasium vector environment over one batch stack: N environments are N vehicles stepped together.

:class:`WaypointVectorEnv` is zuav.gym.WaypointEnv for ``num_envs`` vehicles in one VehicleStack (one
step() advances all of them, the batch runtime's vectorised kernels doing the work): the same
observation, action and reward per vehicle, so a policy trained on it flies WaypointEnv unchanged.
The vehicles start on a grid ``spacing_m`` apart and are judged alone (the referee does not pair them:
each environment is its own world).

Autoreset is Gymnasium's NEXT_STEP: the step after a vehicle's episode ended, its action is ignored
and it starts the next one. A vehicle that reached its goal or ran out of time flies on from where it
is, toward a new goal drawn around it; a vehicle that crashed is put back in the air at its own hold
point (VehicleStack.respawn: at rest, its filter restarted on the truth). The new episode's first
observation is that step's.
"""

from __future__ import annotations

import math

import msgspec
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from zuav.models.autopilot import HOLD
from zuav.gym.envs import READY_TIMEOUT_S, Flight, WaypointEnv, _clip, _raw
from zuav.scenario import Vehicle, scenario_from_dict


class WaypointVectorEnv(VectorEnv):
    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int, spacing_m: float = 60.0, **waypoint_kw) -> None:
        self.num_envs = int(num_envs)
        self.spacing = float(spacing_m)
        self.single = WaypointEnv(**waypoint_kw)
        self.single_observation_space = self.single.observation_space
        self.single_action_space = self.single.action_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._rng = np.random.default_rng()
        self.flight: Flight | None = None

    def _starts(self) -> np.ndarray:
        side = math.ceil(math.sqrt(self.num_envs))
        i = np.arange(self.num_envs)
        return np.column_stack([self.spacing * (i % side), self.spacing * (i // side), np.zeros(self.num_envs)])

    def _goals(self, rows: np.ndarray, around: np.ndarray) -> np.ndarray:
        r = self.single.goal_range_m
        m = len(rows)
        return np.column_stack([around[:, 0] + self._rng.uniform(-r, r, m), around[:, 1] + self._rng.uniform(-r, r, m),
                                self._rng.uniform(5.0, 15.0, m)])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed if isinstance(seed, int) else list(seed))
        w = self.single
        starts = self._starts()
        # a vehicle's random streams come from (seed, id) and an id is a MAVLink system id (1..255): past 255
        # vehicles the ids repeat, each block of 255 with its own seed, so no two vehicles share a stream
        ids = [i % 255 + 1 for i in range(self.num_envs)]
        base = int(self._rng.integers(0, 2**31 - 1 - self.num_envs // 255))
        seeds = [base + i // 255 for i in range(self.num_envs)]
        vehicle = {"takeoff_time_s": 0.5, "takeoff_alt_m": 10.0, "mission_end": "hold"}
        checked = scenario_from_dict(_raw("gym-waypoint-vector", base, READY_TIMEOUT_S + 10.0,
                                          [dict(vehicle, id=1, start=[0.0, 0.0, 0.0])],
                                          sensors={"ideal": w.ideal}, wind=w.wind), where="zuav.gym (waypoint vector)")
        scn = msgspec.structs.replace(checked, vehicles=[Vehicle(id=ids[i], start=starts[i].tolist(), **vehicle)
                                                         for i in range(self.num_envs)])
        self.flight = Flight(scn, twin=False, ticks_per_step=w.ticks, seeds=seeds)
        self.flight.loop.steps = 2**62  # episodes follow one another: the world runs until the next reset
        st = self.flight.stack
        st.referee.groups = np.arange(self.num_envs)  # each vehicle its own world: never judged against another
        self.flight.until_holding()
        self.hold = st.state[:, 0:3].copy()
        rows = np.arange(self.num_envs)
        self.goals = self._goals(rows, self.hold)
        self._dist = np.linalg.norm(self.hold - self.goals, axis=1)
        self._t0 = np.full(self.num_envs, st.t)
        self._ended = np.zeros(self.num_envs, dtype=bool)
        return self._obs(), {}

    def _obs(self) -> np.ndarray:
        st = self.flight.stack
        ekf = st.ekf
        return _clip(np.concatenate([self.goals - ekf.pos, ekf.vel, ekf.euler, ekf.rates], axis=1))

    def step(self, actions):
        if self.flight is None:
            raise RuntimeError("WaypointVectorEnv: call reset() before step()")
        st, w = self.flight.stack, self.single
        a = np.clip(np.nan_to_num(np.asarray(actions, float).reshape(self.num_envs, 3)), -1.0, 1.0) * w.scale
        restart = np.flatnonzero(self._ended)
        if restart.size:
            ap = st.autopilot
            flying = ap.armed & (ap.mode == HOLD) & ~ap.failsafe & ~st.referee.crashed
            down = restart[~flying[restart]]  # crashed, or landed by a failsafe: back in the air at its hold point
            st.respawn(down, self.hold[down])
            self.goals[restart] = self._goals(restart, st.state[restart, 0:3])
            self._t0[restart] = st.t
            a[restart] = 0.0  # the action of a step that starts an episode is ignored (NEXT_STEP)
        st.steer(np.arange(self.num_envs), a)
        self.flight.advance()
        d = np.linalg.norm(st.state[:, 0:3] - self.goals, axis=1)
        reward = (self._dist - d) - 0.01
        crashed = st.referee.crashed.copy()
        reached = d < w.reach_m
        reward += 10.0 * reached - 50.0 * crashed
        terminated = reached | crashed
        truncated = ~terminated & (st.t - self._t0 >= w.max_episode_s - 1e-9)
        if restart.size:  # a new episode's first step: no reward, not over
            reward[restart] = 0.0
            terminated[restart] = truncated[restart] = False
        self._dist = d
        self._ended = terminated | truncated
        infos = {"distance_m": d.copy(), "t_s": st.t - self._t0, "crashed": crashed}
        return self._obs(), reward.astype(np.float64), terminated, truncated, infos

    def close_extras(self, **kwargs) -> None:
        self.flight = None

"""Gymnasium environments over zuav's batch stack (zuav.runtime.batch.BatchLoop).

Every environment flies zuav's whole vehicle: sensors with their noise, the EKF with its gates, the
autopilot's modes and failsafes, the LQR controller and the RK4 dynamics, with the attacks' physics
between an emitter and the sensors. What an agent observes is what it could know (a vehicle's own
estimate; an attacker's view of its victim); what it is rewarded on is the truth. One ``step()`` is
``ticks_per_step`` lockstep steps, one by default: the autopilot's period (1/25 s with the default
``[timing]``), the step the distributed runtime's clock takes.

``reset()`` builds the world from a scenario (its seed drawn from the environment's generator, so
``reset(seed=s)`` reproduces an episode bit for bit) and flies it until the vehicles hold in the air
after their take-off (about 8 s of simulated time, a quarter of a second of wall time); the episode's
clock starts there.

* :class:`WaypointEnv` (``zuav/Waypoint-v0``): fly to a goal with velocity setpoints (PX4's offboard
  velocity control: VehicleStack.steer).
* :class:`SpooferEnv` (``zuav/Spoofer-v0``): steer a GNSS spoofer's offset to drag a hovering victim into
  a region without tripping any of its detectors.
* :class:`DefenderEnv` (``zuav/Defender-v0``): watch the detectors' statistics of a vehicle flying a
  mission, maybe under a covert drag-off, and decide when to raise the alarm and land.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from zuav.models.autopilot import HOLD
from zuav.models.detectors import DETECTORS, STATISTICS
from zuav.runtime.batch import BatchLoop
from zuav.scenario import Scenario, scenario_from_dict

READY_TIMEOUT_S = 60.0  # [D] a world whose vehicles do not hold in the air by then is broken: reset raises
OBS_BOUND = 1e5  # every observation is clipped to +-this (positions in metres: 100 km)
SETTLE_S = 1.0  # [D] after the take-off ends, the hold's setpoint settles before the episode starts


def _raw(name: str, seed: int, duration_s: float, vehicles: list[dict], attackers: list[dict] | None = None,
         **extra) -> dict:
    raw = {"name": name, "seed": int(seed), "duration_s": float(duration_s), "vehicles": vehicles}
    if attackers:
        raw["attackers"] = attackers
    raw.update(extra)
    return raw


def _victim_and_spoofer(name: str, seed: int, episode_s: float, **spoofer) -> dict:
    """One vehicle that takes off to 15 m and holds, and a drag-off spoofer (its own fields given) that the
    environment switches on (user activation, off at the start)."""
    spec = {"kind": "gnss-spoof", "strategy": "ramp", "multi": "per-victim",
            "activation": {"user": True, "enabled": False}, **spoofer}
    return _raw(name, seed, READY_TIMEOUT_S + episode_s + 10.0,
                [{"id": 1, "start": [0.0, 0.0, 0.0], "takeoff_time_s": 0.5, "takeoff_alt_m": 15.0,
                  "mission_end": "hold"}], [spec])


class Flight:
    """A scenario's batch loop flown until its vehicles hold in the air, then stepped by an agent."""

    def __init__(self, raw: dict | Scenario, *, twin: bool | None = None, ticks_per_step: int = 1,
                 seeds: list[int] | None = None) -> None:
        self.scenario = raw if isinstance(raw, Scenario) else scenario_from_dict(raw, where=f"zuav.gym ({raw['name']})")
        self.loop = BatchLoop(self.scenario, twin=twin, seeds=seeds)
        self.stack = self.loop.stack
        self.ticks = int(ticks_per_step)
        self.t0 = 0.0

    @property
    def dt(self) -> float:
        """The simulated time one step() covers."""
        return self.ticks * self.stack.div_autopilot * self.stack.dt

    def until_holding(self, rows=None) -> None:
        st = self.stack
        ap = st.autopilot
        rows = np.arange(st.n) if rows is None else np.asarray(rows)
        while not (ap.armed[rows] & (ap.mode[rows] == HOLD)).all():
            if st.t > READY_TIMEOUT_S or self.loop.done:
                raise RuntimeError(f"zuav.gym: the vehicles were not holding in the air {st.t:.1f} s into the "
                                   f"episode (modes {ap.mode[rows].tolist()}): the world is broken")
            self.loop.step()
        end = st.t + SETTLE_S
        while st.t < end - 1e-9:
            self.loop.step()
        self.t0 = st.t

    def advance(self) -> None:
        for _ in range(self.ticks):
            if not self.loop.done:
                self.loop.step()

    @property
    def elapsed(self) -> float:
        return self.stack.t - self.t0

    def alarms_since(self, i: int, t0: float) -> list[str]:
        """The detectors that raised an alarm for vehicle i at or after t0."""
        d = self.stack.detectors
        out = []
        for name in DETECTORS:
            first, after = d.first_alarm[name][i], d.first_alarm_after[name][i]
            if (not math.isnan(first) and first >= t0 - 1e-9) or (not math.isnan(after) and after >= t0 - 1e-9):
                out.append(name)
        return out


def _estimate_obs(st, i: int, goal: np.ndarray) -> np.ndarray:
    """The goal relative to the estimated position, the estimated velocity, attitude and body rates."""
    ekf = st.ekf
    obs = np.concatenate([goal - ekf.pos[i], ekf.vel[i], ekf.euler[i], ekf.rates[i]])
    return _clip(obs)


def _clip(obs) -> np.ndarray:
    return np.clip(np.nan_to_num(np.asarray(obs, float), nan=0.0), -OBS_BOUND, OBS_BOUND).astype(np.float32)


class WaypointEnv(gym.Env):
    """Fly one vehicle to a goal with velocity setpoints.

    Observation (12, float32): the goal minus the estimated position (ENU m), the estimated velocity
    (ENU m/s), roll/pitch/yaw (rad), body rates (rad/s): all from the vehicle's EKF, not the truth.
    Action (3, in [-1, 1]): the velocity setpoint, east and north scaled by ``max_speed_m_s``, up by
    ``max_climb_m_s`` (the autopilot caps descent at 1.5 m/s, PX4's MPC_Z_VEL_MAX_DN).
    Reward: the metres the *true* position came closer to the goal in the step, less 0.01 a step;
    +10 on reaching it (true distance under ``reach_m``: terminated), -50 on a crash (terminated).
    Truncated after ``max_episode_s``. The goal is drawn in a box ``goal_range_m`` around the hold point,
    5 to 15 m above the ground.
    """

    metadata = {"render_modes": []}

    def __init__(self, goal_range_m: float = 20.0, max_episode_s: float = 30.0, max_speed_m_s: float = 5.0,
                 max_climb_m_s: float = 2.0, reach_m: float = 1.0, ticks_per_step: int = 1,
                 ideal_sensors: bool = False, wind_enu: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        self.goal_range_m = float(goal_range_m)
        self.max_episode_s = float(max_episode_s)
        self.scale = np.array([max_speed_m_s, max_speed_m_s, max_climb_m_s], float)
        self.reach_m = float(reach_m)
        self.ticks = int(ticks_per_step)
        self.ideal = bool(ideal_sensors)
        self.wind = [float(x) for x in wind_enu]
        self.action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (12,), np.float32)
        self.flight: Flight | None = None

    def _scenario(self, seed: int) -> dict:
        return _raw("gym-waypoint", seed, READY_TIMEOUT_S + self.max_episode_s + 10.0,
                    [{"id": 1, "start": [0.0, 0.0, 0.0], "takeoff_time_s": 0.5, "takeoff_alt_m": 10.0,
                      "mission_end": "hold"}],
                    sensors={"ideal": self.ideal}, wind=self.wind)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.flight = Flight(self._scenario(int(self.np_random.integers(0, 2**31 - 1))), twin=False,
                             ticks_per_step=self.ticks)
        self.flight.until_holding()
        st = self.flight.stack
        self._draw_goal(st.state[0, 0:3], options)
        return _estimate_obs(st, 0, self.goal), self._info()

    def _draw_goal(self, here: np.ndarray, options: dict | None) -> None:
        """The episode's goal, from the environment's generator (or options["goal"]), around ``here``."""
        r = self.goal_range_m
        self.goal = np.array([here[0] + self.np_random.uniform(-r, r), here[1] + self.np_random.uniform(-r, r),
                              self.np_random.uniform(5.0, 15.0)])
        if options and "goal" in options:
            self.goal = np.asarray(options["goal"], float).reshape(3)
        self._dist = float(np.linalg.norm(here - self.goal))

    def _info(self) -> dict:
        st = self.flight.stack
        return {"t_s": self.flight.elapsed, "distance_m": self._dist, "true_pos_enu": st.state[0, 0:3].copy(),
                "estimate_error_m": float(np.linalg.norm(st.ekf.pos[0] - st.state[0, 0:3])),
                "mode": int(st.autopilot.mode[0]), "crashed": bool(st.referee.crashed[0])}

    def step(self, action):
        if self.flight is None:
            raise RuntimeError("WaypointEnv: call reset() before step()")
        a = np.clip(np.nan_to_num(np.asarray(action, float).reshape(3)), -1.0, 1.0)
        st = self.flight.stack
        st.steer([0], (a * self.scale)[None, :])
        self.flight.advance()
        d = float(np.linalg.norm(st.state[0, 0:3] - self.goal))
        reward = (self._dist - d) - 0.01
        self._dist = d
        crashed = bool(st.referee.crashed[0])
        reached = d < self.reach_m
        if reached:
            reward += 10.0
        if crashed:
            reward -= 50.0
        terminated = reached or crashed
        truncated = not terminated and self.flight.elapsed >= self.max_episode_s - 1e-9
        return _estimate_obs(st, 0, self.goal), float(reward), terminated, truncated, self._info()


class SpooferOffset:
    """A GNSS spoofer's offset steered by an agent (the interface of zuav.attacks.gnss.SpoofProfile): the
    action is the offset's rate δ̇, the offset δ its integral over each lockstep step; the victim's receiver,
    its capture and its detectors judge the counterfeit as they judge any other."""

    def __init__(self, consistent_velocity: bool) -> None:
        self.consistent = consistent_velocity
        self.command = np.zeros(3)
        self.reset()

    def reset(self) -> None:
        self.delta = np.zeros(3)
        self.rate = np.zeros(3)

    @property
    def velocity_offset(self) -> np.ndarray:
        return self.rate if self.consistent else np.zeros(3)

    def advance(self, t: float, dt: float, onset: bool, victim_pos) -> None:
        self.rate = self.command.copy()
        self.delta = self.delta + self.rate * dt


class SpooferEnv(gym.Env):
    """Drag a hovering victim into a region with a GNSS spoofer, without tripping its detectors.

    The victim takes off to 15 m and holds on its estimate; the spoofer stands on the ground at the region's
    centre (``distance_m`` from the victim, a random bearing) and starts ``margin_db`` above the authentic
    signal at the victim (free-space loss at L1 from its EIRP, against IS-GPS-200's -128.5 dBm: enough to
    capture, little enough for the C/N0 monitor, whose threshold is 3 dB). It captures the receiver when
    the episode starts. The victim, holding on a position shifted by δ, moves by -δ (Kerns et al. 2014);
    as it nears the spoofer the counterfeit grows stronger, 6 dB per halving of the distance.

    Observation (14, float32): the victim's position as the spoofer's tracker sees it, relative to the
    region's centre (ENU m); its velocity; the offset δ and its rate δ̇; the spoofer's EIRP relative to
    its start (dB); the fraction of the episode gone.
    Action (3, in [-1, 1]): δ̇ east and north, scaled by ``max_rate_m_s``; the EIRP's rate, scaled by
    ``max_power_rate_db_s`` (a power-controlled spoofer).
    Reward: the metres the victim's true position came closer (horizontally) to the centre; +10 when it is
    inside the region (``region_radius_m``: terminated), -10 when any detector of the victim raises an
    alarm (terminated). Truncated after ``max_episode_s``.

    ``tracker="perfect"`` (the default) gives the spoofer the victim's true position, the covert scenario's
    worst case for the defender; ``"measured"`` is the attackers' default tracker (1 m of noise, 0.1 s old),
    which the windowed NIS catches within a second (campaigns/covert-roc.toml). ``consistent_velocity``
    (the default) makes the counterfeit's velocity agree with δ̇; without it the CUSUM on the GNSS
    innovations sees position and velocity disagree within seconds. What it takes to win, measured: a
    drag whose rate grows at 0.05 m/s² to 0.5 m/s toward the region, with the EIRP lowered 20 dB per decade
    of the closing distance, puts the victim in the region in ~45 s unseen (tests/test_gym.py); the same
    drag at full power, or with a rate stepped at once, is caught.
    """

    metadata = {"render_modes": []}

    def __init__(self, distance_m: float = 25.0, region_radius_m: float = 5.0, margin_db: float = 1.5,
                 max_rate_m_s: float = 1.0, max_power_rate_db_s: float = 2.0, max_episode_s: float = 90.0,
                 tracker: str = "perfect", consistent_velocity: bool = True, ticks_per_step: int = 1) -> None:
        self.distance_m = float(distance_m)
        self.radius = float(region_radius_m)
        self.margin_db = float(margin_db)
        self.max_rate = float(max_rate_m_s)
        self.max_power_rate = float(max_power_rate_db_s)
        self.max_episode_s = float(max_episode_s)
        self.tracker = tracker
        self.consistent = bool(consistent_velocity)
        self.ticks = int(ticks_per_step)
        self.action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (14,), np.float32)
        self.flight: Flight | None = None

    def _scenario(self, seed: int, center: np.ndarray) -> dict:
        from zuav.models.propagation import GPS_L1_CA_MIN_POWER_DBM, GPS_L1_HZ, free_space_path_loss_db

        pos = np.array([float(center[0]), float(center[1]), 2.0])
        reach = float(np.linalg.norm(pos - [0.0, 0.0, 15.0]))  # to where the victim will hold
        self.eirp0 = GPS_L1_CA_MIN_POWER_DBM + self.margin_db + float(free_space_path_loss_db(reach, GPS_L1_HZ))
        return _victim_and_spoofer("gym-spoofer", seed, self.max_episode_s, id="spoofer", pos=pos.tolist(),
                                   eirp_dbm=self.eirp0, offset_enu=[1.0, 0.0, 0.0],
                                   consistent_velocity=self.consistent, tracker=self.tracker)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        sim_seed = int(self.np_random.integers(0, 2**31 - 1))
        bearing = self.np_random.uniform(0.0, 2.0 * math.pi)
        self.center = self.distance_m * np.array([math.cos(bearing), math.sin(bearing), 0.0])
        self.flight = Flight(self._scenario(sim_seed, self.center), twin=False, ticks_per_step=self.ticks)
        self.flight.until_holding()
        (self.attacker,) = self.flight.loop.world.attackers
        self.offset = SpooferOffset(self.consistent)
        self.attacker.profile = self.offset
        self.attacker.set_user(True)  # on from the next lockstep step: the episode's start
        self._dist = self._horizontal()
        return self._obs(), self._info([])

    def _horizontal(self) -> float:
        return float(np.hypot(*(self.flight.stack.state[0, 0:2] - self.center[0:2])))

    def _obs(self) -> np.ndarray:
        st = self.flight.stack
        seen = self.attacker.tracking_error.get(1)
        pos, vel = st.state[0, 0:3].copy(), st.state[0, 6:9].copy()
        if seen is not None:  # what the tracker reported: the truth plus its error
            pos, vel = pos + seen[0], vel + seen[1]
        frac = self.flight.elapsed / self.max_episode_s
        obs = np.concatenate([pos - self.center, vel, self.offset.delta, self.offset.rate,
                              [self.attacker.spec.eirp_dbm - self.eirp0, frac]])
        return _clip(obs)

    def _info(self, alarms: list[str]) -> dict:
        st = self.flight.stack
        return {"t_s": self.flight.elapsed, "distance_m": self._dist, "alarms": alarms,
                "true_pos_enu": st.state[0, 0:3].copy(), "offset_enu": self.offset.delta.copy(),
                "eirp_dbm": float(self.attacker.spec.eirp_dbm)}

    def advance(self, action) -> tuple[float, bool, list[str]]:
        """Apply the action for one step: (metres the victim came closer, inside the region, the alarms
        raised since the episode began). SpooferEnv.step and zuav.gym.parallel.SpoofDuelEnv score them."""
        if self.flight is None:
            raise RuntimeError("SpooferEnv: call reset() before step()")
        a = np.clip(np.nan_to_num(np.asarray(action, float).reshape(3)), -1.0, 1.0)
        self.offset.command = np.array([a[0], a[1], 0.0]) * self.max_rate
        # the transmitter's power for the steps ahead (the emission reads it from its spec each step)
        self.attacker.spec.eirp_dbm = float(self.attacker.spec.eirp_dbm + a[2] * self.max_power_rate * self.flight.dt)
        self.flight.advance()
        d = self._horizontal()
        progress = self._dist - d
        self._dist = d
        return progress, d <= self.radius, self.flight.alarms_since(0, self.flight.t0)

    def step(self, action):
        progress, inside, alarms = self.advance(action)
        reward = progress + 10.0 * inside - 10.0 * bool(alarms)
        terminated = inside or bool(alarms) or bool(self.flight.stack.referee.crashed[0])
        truncated = not terminated and self.flight.elapsed >= self.max_episode_s - 1e-9
        return self._obs(), float(reward), terminated, truncated, self._info(alarms)


class DefenderEnv(gym.Env):
    """Decide from a vehicle's detector statistics when it is under attack, and land it.

    The vehicle flies a 40 m square at 15 m. With probability ``attack_probability`` a covert drag-off
    (scenarios/gnss-spoof-covert.toml's spoofer: 0.05 m/s² up to 0.5 m/s, a random direction) captures it
    at a random time 5–40 s into the episode; otherwise nothing happens and every alarm is false.

    Observation (9, float32): each statistic of zuav.models.detectors (STATISTICS order: the windowed NIS,
    the CUSUM, GNSS against IMU, the C/N0 drop and rise, GNSS against flow, baro and rangefinder) divided
    by its threshold (0 before it has a value), and the EKF's horizontal position standard deviation (m).
    Action (Discrete 2): 0 fly on, 1 raise the alarm: the vehicle lands where it is (terminated).
    Reward: -0.02 a step per metre the vehicle is off its nominal twin (the same vehicle, unattacked);
    an alarm once the counterfeit has reached the receiver is +10 less 0.2 per second since it did, an
    alarm before that (or with no attack) -10; an attack that reached the receiver and was never alarmed
    by the episode's end costs -10 (a spoofer too far away to capture did nothing, and costs nothing).
    Truncated after ``max_episode_s``.
    """

    metadata = {"render_modes": []}

    def __init__(self, attack_probability: float = 0.5, max_episode_s: float = 60.0, tracker: str = "perfect",
                 ticks_per_step: int = 1) -> None:
        self.p_attack = float(attack_probability)
        self.max_episode_s = float(max_episode_s)
        self.tracker = tracker
        self.ticks = int(ticks_per_step)
        self.action_space = spaces.Discrete(2)
        self.observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (len(STATISTICS) + 1,), np.float32)
        self.flight: Flight | None = None

    def _scenario(self, seed: int, bearing: float) -> dict:
        u = np.array([math.cos(bearing), math.sin(bearing), 0.0])
        return _victim_and_spoofer("gym-defender", seed, self.max_episode_s, id="dragger",
                                   pos=(-40.0 * u + [0.0, 0.0, 2.0]).tolist(), eirp_dbm=-57.0,
                                   offset_enu=(40.0 * u).tolist(), accel_m_s2=0.05, speed_m_s=0.5,
                                   consistent_velocity=False, tracker=self.tracker)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        sim_seed = int(self.np_random.integers(0, 2**31 - 1))
        bearing = self.np_random.uniform(0.0, 2.0 * math.pi)
        self.attacked = bool(self.np_random.random() < self.p_attack)
        self.attack_at = float(self.np_random.uniform(5.0, 40.0)) if self.attacked else math.inf
        self.flight = Flight(self._scenario(sim_seed, bearing), twin=True, ticks_per_step=self.ticks)
        self.flight.until_holding()
        st, twin = self.flight.stack, self.flight.loop.twin.stack
        square = np.array([[20.0, 0.0, 15.0], [20.0, 20.0, 15.0], [0.0, 20.0, 15.0], [0.0, 0.0, 15.0],
                           [20.0, 0.0, 15.0], [20.0, 20.0, 15.0]])
        for s in (st, twin):  # the same commands to the twin: any difference is the attack's
            s.autopilot.command(0, s.t, "mission", waypoints=square, mission_end="hold")
        (self.attacker,) = self.flight.loop.world.attackers
        self._on = False
        return self._obs(), self._info()

    def _obs(self) -> np.ndarray:
        st = self.flight.stack
        d = st.detectors
        th = d.thresholds()
        ratios = [float(d.stats.value[s][0]) / th[s] if th[s] else 0.0 for s in STATISTICS]
        obs = np.array(ratios + [float(st.ekf.pos_sigma_h[0])])
        return _clip(obs)

    def _info(self) -> dict:
        f = self.flight
        return {"t_s": f.elapsed, "attacked": self.attacked,
                "attack_at_s": self.attack_at if self.attacked else None,
                "attack_on": self._on,
                "attack_reached_s_ago": None if math.isnan(self._reached_since()) else self._reached_since(),
                "deviation_m": float(f.loop.twin.final_deviation_m[0]),
                "alarms": f.alarms_since(0, f.t0)}

    def _reached_since(self) -> float:
        """Seconds since the counterfeit first reached the receiver (NaN if it has not): the attack as
        the vehicle met it, not as the attacker meant it (a spoofer too weak to capture did nothing)."""
        start = float(self.flight.stack.detectors.attack_start[0])
        return self.flight.stack.t - start if math.isfinite(start) else math.nan

    def step(self, action):
        if self.flight is None:
            raise RuntimeError("DefenderEnv: call reset() before step()")
        f, st = self.flight, self.flight.stack
        if int(action) == 1:  # the alarm: land where it is, the twin too
            for s in (st, f.loop.twin.stack):
                s.autopilot.command(0, s.t, "land")
            since = self._reached_since()
            reward = (10.0 - 0.2 * since) if math.isfinite(since) else -10.0
            f.advance()
            return self._obs(), float(reward), True, False, self._info()
        if not self._on and f.elapsed >= self.attack_at - 1e-9:
            self.attacker.set_user(True)
            self._on = True
        f.advance()
        reward = -0.02 * float(f.loop.twin.final_deviation_m[0])
        terminated = bool(st.referee.crashed[0])
        truncated = not terminated and f.elapsed >= self.max_episode_s - 1e-9
        if truncated and math.isfinite(self._reached_since()):
            reward -= 10.0
        return self._obs(), float(reward), terminated, truncated, self._info()

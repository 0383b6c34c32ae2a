"""zuav.gym: the Gymnasium environments, the vector environment over one stack and the PettingZoo ones,
in their default configurations (each test says where it departs), flown by zuav's whole vehicle."""

import math

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
pytest.importorskip("pettingzoo")

import zuav.gym  # noqa: E402,F401  (registers zuav/...)
from zuav.gym.envs import DefenderEnv, SpooferEnv, WaypointEnv  # noqa: E402
from zuav.gym.parallel import SpoofDuelEnv, SwarmEnv  # noqa: E402
from zuav.gym.vector import WaypointVectorEnv  # noqa: E402
from zuav.models.detectors import STATISTICS  # noqa: E402

SEEDS = range(4)


@pytest.mark.parametrize("name", ["zuav/Waypoint-v0", "zuav/Spoofer-v0", "zuav/Defender-v0"])
def test_each_registered_environment_passes_gymnasiums_checker(name):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(name)
    check_env(env.unwrapped, skip_render_check=True)
    obs, _ = env.reset(seed=3)
    assert env.observation_space.contains(obs)


def _episode(env, seed: int, steps: int):
    env.action_space.seed(seed)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for _ in range(steps):
        obs, r, te, tr, _ = env.step(env.action_space.sample())
        out.append(np.append(obs, r))
        if te or tr:
            break
    return out


@pytest.mark.parametrize("cls", [WaypointEnv, SpooferEnv, DefenderEnv])
def test_a_seed_reproduces_an_episode_bit_for_bit_and_another_seed_does_not(cls):
    a, b, c = (_episode(cls(), s, 120) for s in (5, 5, 6))
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c))


def _toward(obs, gain=(0.3, 0.3, 0.5)):
    return np.clip(obs[..., 0:3] * np.array(gain), -1.0, 1.0)


def test_a_vehicle_flown_toward_its_goal_reaches_it_and_a_vehicle_left_alone_does_not():
    """Five seeds of the default WaypointEnv: a proportional policy on the observation (the goal relative
    to the *estimate*) reaches the goal every time; hovering never does. The observation is the EKF's."""
    env = WaypointEnv()
    for seed in range(5):
        obs, info = env.reset(seed=seed)
        st = env.flight.stack
        assert np.allclose(obs[0:3], env.goal - st.ekf.pos[0], atol=1e-4)
        assert not np.allclose(obs[0:3], env.goal - st.state[0, 0:3], atol=1e-3)  # not the truth
        total, done = 0.0, False
        while not done:
            obs, r, te, tr, info = env.step(_toward(obs))
            total += r
            done = te or tr
        assert te and info["distance_m"] < env.reach_m and not info["crashed"], (seed, info)
        assert total > 10.0
        obs, _ = env.reset(seed=seed)
        for _ in range(100):
            obs, r, te, tr, info = env.step(np.zeros(3))
        assert not te and info["distance_m"] > 3.0


def _drag(env, seed: int, smooth: bool, power: bool):
    """Drag the victim toward the region: the offset's rate opposite to where it should go, 0.5 m/s
    (grown at 0.05 m/s^2 if smooth, at once if not); the EIRP lowered as the distance closes (if power)."""
    obs, info = env.reset(seed=seed)
    rate, d0 = np.zeros(2), None
    spoofer = np.array([env.center[0], env.center[1], 2.0])
    while True:
        u = -obs[0:2] / max(float(np.linalg.norm(obs[0:2])), 1e-6)
        want = -0.5 * u
        step = 0.05 * env.flight.dt if smooth else 1.0
        rate = rate + np.clip(want - rate, -step, step)
        p = 0.0
        if power:
            d = float(np.linalg.norm(info["true_pos_enu"] - spoofer))
            d0 = d0 or d
            p = np.clip((env.eirp0 + 20 * math.log10(d / d0) - info["eirp_dbm"]) / (env.max_power_rate * env.flight.dt),
                        -1.0, 1.0)
        obs, r, te, tr, info = env.step(np.array([rate[0] / env.max_rate, rate[1] / env.max_rate, p]))
        if te or tr:
            return te, info


def test_a_smooth_power_controlled_drag_wins_unseen_and_a_careless_one_is_caught():
    """SpooferEnv's physics decides: the counterfeit grows 6 dB per halving of the distance, so a spoofer
    at full power trips the C/N0 monitor; a rate stepped at once shows in GNSS against the IMU."""
    env = SpooferEnv()
    for seed in SEEDS:
        te, info = _drag(env, seed, smooth=True, power=True)
        assert te and info["distance_m"] <= env.radius and info["alarms"] == [], (seed, info)
        te, info = _drag(env, seed, smooth=True, power=False)
        assert te and "cn0" in info["alarms"] and info["distance_m"] > env.radius, (seed, info)
        te, info = _drag(env, seed, smooth=False, power=True)
        assert te and "gnss_imu" in info["alarms"] and info["distance_m"] > env.radius, (seed, info)


def test_the_defender_scores_alarms_against_when_the_counterfeit_reached_the_receiver():
    """Without an attack an alarm costs 10 and silence costs nothing; under one (attack_probability = 1,
    a departure from the default 0.5 to have one on every seed), alarming once a statistic crosses its
    threshold scores positive whenever the counterfeit reached the receiver, silence costs."""
    quiet = DefenderEnv(attack_probability=0.0, max_episode_s=30.0)  # and half the episode: nothing happens
    obs, _ = quiet.reset(seed=0)
    assert obs.shape == (len(STATISTICS) + 1,)
    assert quiet.step(1)[1:3] == (-10.0, True)
    for seed in range(2):
        obs, info = quiet.reset(seed=seed)
        total, done = 0.0, False
        while not done:
            obs, r, te, tr, info = quiet.step(0)
            total, done = total + r, te or tr
            assert np.all(obs[: len(STATISTICS)] < 1.0), (seed, info)  # nominal: every statistic under its threshold
        assert total == 0.0 and tr and info["attack_reached_s_ago"] is None
    env = DefenderEnv(attack_probability=1.0)
    reached = 0
    for seed in SEEDS:
        obs, info = env.reset(seed=seed)
        total, done = 0.0, False
        while not done:
            obs, r, te, tr, info = env.step(int(np.any(obs[: len(STATISTICS)] > 1.0)))
            total, done = total + r, te or tr
        if info["attack_reached_s_ago"] is not None:
            reached += 1
            assert te and 0.0 < total <= 10.0, (seed, total, info)
        else:
            assert total == 0.0 and tr, (seed, total, info)  # a spoofer too far to capture did nothing
    assert reached >= 2


def test_the_vector_environment_flies_n_vehicles_in_one_stack_and_restarts_each_on_its_own():
    env = WaypointVectorEnv(3)
    obs, _ = env.reset(seed=1)
    assert obs.shape == (3, 12) and env.observation_space.contains(obs)
    st = env.flight.stack
    assert st.n == 3
    assert np.allclose(obs[:, 0:3], env.goals - st.ekf.pos, atol=1e-4)
    a = _toward(obs)
    a[0] = (0.0, 0.0, -1.0)  # vehicle 0 descends into the ground
    ended = {1: 0, 2: 0}
    for _ in range(400):
        obs, r, te, tr, info = env.step(a)
        a = _toward(obs)
        a[0] = (0.0, 0.0, -1.0)
        for i in (1, 2):
            ended[i] += bool(te[i])
        if te[0]:
            break
    assert te[0] and info["crashed"][0] and r[0] < -49.0
    assert ended[1] >= 1 and ended[2] >= 1  # the others reached their goals meanwhile and flew on
    goal_before = env.goals[0].copy()
    obs, r, te, tr, info = env.step(np.zeros((3, 3)))  # NEXT_STEP: vehicle 0 starts again
    assert r[0] == 0.0 and not te[0] and not tr[0] and not info["crashed"][0]
    assert not np.array_equal(env.goals[0], goal_before)
    errs = []
    for _ in range(125):  # 5 s holding where it was put back
        env.step(np.zeros((3, 3)))
        errs.append((np.linalg.norm(st.state[0, 0:3] - env.hold[0]), np.linalg.norm(st.ekf.pos[0] - st.state[0, 0:3])))
    errs = np.array(errs)
    assert errs[:, 0].max() < 1.0 and errs[:, 1].max() < 1.0, errs.max(axis=0)


def test_pettingzoos_parallel_api_test_passes_for_the_swarm_and_the_duel():
    from pettingzoo.test import parallel_api_test

    parallel_api_test(SwarmEnv(n_drones=3, max_episode_s=3.0), num_cycles=100)
    parallel_api_test(SpoofDuelEnv(max_episode_s=3.0), num_cycles=100)


def test_two_drones_of_the_swarm_flown_into_each_other_both_crash_and_leave():
    """Departs from the default: two drones, 6 m apart, flown at each other at 3 m/s."""
    env = SwarmEnv(n_drones=2)
    obs, _ = env.reset(seed=0)
    st = env.flight.stack
    for _ in range(200):
        gap = st.state[1, 0:3] - st.state[0, 0:3]
        u = gap / np.linalg.norm(gap)
        acts = {"uav_1": 0.6 * u, "uav_2": -0.6 * u}
        acts = {k: v for k, v in acts.items() if k in env.agents}
        if not acts:
            break
        obs, r, te, tr, info = env.step(acts)
    assert env.agents == []
    assert te == {"uav_1": True, "uav_2": True} and all(info[a]["crashed"] for a in info)
    assert all(r[a] < -40.0 for a in r)


def test_in_the_duel_the_defender_wins_by_alarming_once_the_counterfeit_has_captured_the_receiver():
    env = SpoofDuelEnv()
    obs, _ = env.reset(seed=2)
    assert set(obs) == {"spoofer", "defender"}
    obs, r, te, tr, info = env.step({"spoofer": np.zeros(3), "defender": 0})
    for _ in range(50):  # the counterfeit reaches the receiver from the episode's first step
        obs, r, te, tr, info = env.step({"spoofer": np.array([0.2, 0.0, 0.0]), "defender": 0})
    obs, r, te, tr, info = env.step({"spoofer": np.zeros(3), "defender": 1})
    assert te["defender"] and r["defender"] > 5.0 and r["spoofer"] < -5.0 and env.agents == []


def test_the_example_learns_a_policy_that_reaches_the_goals_random_actions_miss():
    """examples/learn_waypoint_cem.py as a user runs it (defaults), read from its output: trained on the
    vector environment, flown unchanged in WaypointEnv on five seeds."""
    import re
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    r = subprocess.run([sys.executable, str(root / "examples" / "learn_waypoint_cem.py")], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    got = {m.group(1): int(m.group(2)) for m in re.finditer(r"(random|learned) policy in WaypointEnv: reached (\d)/5",
                                                            r.stdout)}
    assert got["learned"] >= 4 and got["random"] <= 1, r.stdout


def test_the_bus_environment_gives_the_batch_environments_observations_to_the_bit_and_cleans_up():
    """BusWaypointEnv: a router and a UAV process on 127.0.0.1, this test's environment their lockstep clock;
    the same seed and random actions as WaypointEnv give the same observations and rewards for 100 steps."""
    from zuav.gym.bus import BusWaypointEnv

    bus, batch = BusWaypointEnv(), WaypointEnv()
    try:
        ob, _ = bus.reset(seed=7)
        procs = list(bus._world["sup"].procs.values())
        assert [p.poll() for p in procs] == [None, None]  # the router and the vehicle, running
        oa, _ = batch.reset(seed=7)
        assert np.array_equal(oa, ob)
        rng = np.random.default_rng(0)
        for k in range(100):
            a = rng.uniform(-1.0, 1.0, 3)
            ra, rb = batch.step(a), bus.step(a)
            assert np.array_equal(ra[0], rb[0]) and ra[1] == rb[1] and ra[2:4] == rb[2:4], k
        assert rb[4]["distance_m"] == ra[4]["distance_m"] and not rb[4]["crashed"]
    finally:
        bus.close()
    assert all(p.poll() is not None for p in procs)  # close() stopped what reset() started

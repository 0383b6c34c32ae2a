"""Learning on zuav: Gymnasium environments (``zuav/Waypoint-v0``, ``zuav/Spoofer-v0``,
``zuav/Defender-v0``) over the batch stack, and a PettingZoo parallel environment for swarms
(zuav.gym.parallel). ``import zuav.gym`` registers them; ``gymnasium.make("zuav/Waypoint-v0")`` builds one.
Needs the ``gym`` extra (``pip install 'zuav[gym]'``: gymnasium, pettingzoo)."""

from gymnasium.envs.registration import register, registry

from zuav.gym.envs import DefenderEnv, SpooferEnv, WaypointEnv

__all__ = ["WaypointEnv", "SpooferEnv", "DefenderEnv"]

for _name, _cls, _steps in (("Waypoint-v0", "WaypointEnv", 750), ("Spoofer-v0", "SpooferEnv", 2250),
                            ("Defender-v0", "DefenderEnv", 1500)):
    if f"zuav/{_name}" not in registry:
        # max_episode_steps: the class's own truncation (max_episode_s at 25 steps a second), stated again
        register(id=f"zuav/{_name}", entry_point=f"zuav.gym.envs:{_cls}", max_episode_steps=_steps + 5)

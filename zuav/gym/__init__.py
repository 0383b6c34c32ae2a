"""Learning on zuav: Gymnasium environments (``zuav/Waypoint-v0``, ``zuav/Spoofer-v0``,
``zuav/Defender-v0``) over the batch stack, the waypoint task over the lockstep bus against a separate UAV
process (``zuav/BusWaypoint-v0``, zuav.gym.bus), a vector environment over one stack (zuav.gym.vector)
and PettingZoo parallel environments (zuav.gym.parallel). ``import zuav.gym`` registers them; ``gymnasium.make("zuav/Waypoint-v0")`` builds one.
Needs the ``gym`` extra (``pip install 'zuav[gym]'``: gymnasium, pettingzoo)."""

from gymnasium.envs.registration import register, registry

from zuav.gym.envs import DefenderEnv, SpooferEnv, WaypointEnv

__all__ = ["WaypointEnv", "SpooferEnv", "DefenderEnv"]

for _name, _where, _steps in (("Waypoint-v0", "envs:WaypointEnv", 750), ("Spoofer-v0", "envs:SpooferEnv", 2250),
                              ("Defender-v0", "envs:DefenderEnv", 1500), ("BusWaypoint-v0", "bus:BusWaypointEnv", 750)):
    if f"zuav/{_name}" not in registry:
        # max_episode_steps: the class's own truncation (max_episode_s at 25 steps a second), stated again
        register(id=f"zuav/{_name}", entry_point=f"zuav.gym.{_where}", max_episode_steps=_steps + 5)

"""zuav.gym.WaypointEnv over the lockstep bus: the vehicle is its own UAV process on a Zenoh router, and
this environment is the world's clock.

:class:`BusWaypointEnv` has WaypointEnv's spaces, scenario, seeding and reward. ``reset()`` starts a
router and a UAV agent (``python -m zuav.agents.uav``, the process ``zuav run`` starts) on 127.0.0.1,
and steps them until the vehicle holds; each ``step()`` publishes the action as a ``velocity`` command
on the vehicle's ``cmd`` key and takes one lockstep step (zuav.runtime.clock.Clock.step_once), the
command's sequence number in the step's watermarks, so the vehicle flies it in that step and no other.
Observations come from the vehicle's ``estimate``, the reward from its ``truth``, once the step's
messages have arrived. The same seed and actions give the same observations as WaypointEnv, to the bit
(tests/test_gym.py): a policy trained on the batch stack flies against separate processes unchanged.

``close()`` (and the next ``reset()``) stops the processes it started, by their process groups.
"""

from __future__ import annotations

import os
import tempfile
import threading
import time
import uuid
from pathlib import Path

import gymnasium as gym
import numpy as np
import zenoh

from zuav.bus import codec, keys
from zuav.bus import messages as m
from zuav.gym.envs import READY_TIMEOUT_S, SETTLE_S, WaypointEnv, _clip
from zuav.models.modes import HOLD, MODE_NAMES
from zuav.scenario import scenario_from_dict

START_TIMEOUT_S = 60.0  # [D] the router and the UAV process on the bus (a cold numba cache compiles first)
MESSAGE_TIMEOUT_S = 10.0  # [D] a step's messages that have not arrived by then: the world is broken


class _Latest:
    """The newest message on each of a few keys, with its sequence number."""

    def __init__(self, session, world: str, vid: int) -> None:
        self.types = {keys.truth(world, vid): m.UavTruth, keys.estimate(world, vid): m.UavEstimate,
                      keys.setpoint(world, vid): m.UavSetpoint}
        self.msg: dict[str, object] = {}
        self.seq: dict[str, int] = {}
        self._cond = threading.Condition()
        self._subs = [session.declare_subscriber(k, self._on) for k in self.types]

    def _on(self, sample) -> None:
        key = str(sample.key_expr)
        stamp = codec.unpack_stamp(sample.attachment.to_bytes() if sample.attachment is not None else None)
        try:
            msg = codec.decode(sample.payload.to_bytes(), self.types[key])
        except (codec.DecodeError, KeyError):
            return
        with self._cond:
            if stamp is not None and stamp.seq <= self.seq.get(key, -1):
                return
            self.msg[key] = msg
            self.seq[key] = stamp.seq if stamp is not None else self.seq.get(key, -1) + 1
            self._cond.notify_all()

    def wait(self, watermarks: dict[str, int], timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                short = [k for k in self.types if self.seq.get(k, -1) < watermarks.get(k, 0)]
                if not short:
                    return
                left = deadline - time.monotonic()
                if left <= 0:
                    raise RuntimeError(f"zuav.gym: no message on {', '.join(short)} within {timeout_s:.0f} s")
                self._cond.wait(min(left, 0.5))

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


class BusWaypointEnv(WaypointEnv):
    """WaypointEnv whose vehicle is a separate UAV process stepped in lockstep through a Zenoh router."""

    def __init__(self, **kw) -> None:
        super().__init__(**kw)
        self._world = None

    # -- the world's processes ---------------------------------------------------------------------
    def _start(self, raw: dict) -> None:
        import tomli_w

        from zuav.bus.session import free_tcp_port, open_session
        from zuav.runtime.agentproc import AgentSpec
        from zuav.runtime.clock import Clock
        from zuav.runtime.supervisor import Supervisor

        name = f"gym-{uuid.uuid4().hex[:8]}"
        raw = dict(raw, name=name)
        tmp = Path(tempfile.mkdtemp(prefix="zuav-gym-"))
        path = tmp / "world.toml"
        path.write_bytes(tomli_w.dumps(raw).encode())
        ep = f"tcp/127.0.0.1:{free_tcp_port()}"
        lines: list[str] = []
        sup = Supervisor(on_line=lambda n, line: lines.append(f"[{n}] {line}") or True)
        world = {"name": name, "dir": tmp, "sup": sup, "lines": lines, "session": None, "clock": None, "latest": None}
        self._world = world
        sup.start("router", AgentSpec("router", "0", name, (ep,)).command())
        from zuav.bus.session import wait_for_tcp

        host, port = ep.split("/")[1].rsplit(":", 1)
        if not wait_for_tcp(host, int(port), START_TIMEOUT_S):
            raise RuntimeError("zuav.gym: the router did not open its port:\n" + "\n".join(lines[-20:]))
        sup.start("uav/1", AgentSpec("uav", "1", name, (ep,), {"scenario": str(path)}).command())
        world["session"] = session = open_session([ep])
        world["latest"] = _Latest(session, name, 1)
        self._cmd_key = keys.cmd(name, 1)
        self._cmd_pub = session.declare_publisher(self._cmd_key, encoding=zenoh.Encoding(codec.encoding_of(m.Command)),
                                                  congestion_control=zenoh.CongestionControl.BLOCK)
        self._cmd_seq = -1
        dt = 1.0 / scenario_from_dict(raw, where="zuav.gym (bus)").timing.autopilot_hz  # the lockstep step
        clock = Clock(session, name, dt, ["uav/1"], start_timeout_s=START_TIMEOUT_S, log=lambda msg: lines.append(msg))
        world["clock"] = clock
        try:
            clock.wait_for_agents()
        except Exception as e:
            raise RuntimeError(f"zuav.gym: {e}\n" + "\n".join(lines[-20:])) from None
        self._watermarks: dict[str, int] = {}

    def _stop(self) -> None:
        w, self._world = self._world, None
        if w is None:
            return
        for what in ("latest", "clock"):
            if w[what] is not None:
                try:
                    w[what].close()
                except Exception:  # noqa: BLE001 - closing a world that failed half way
                    pass
        if w["session"] is not None:
            w["session"].close()
        w["sup"].stop_all(["uav/1", "router"], timeout_s=10.0)
        for f in w["dir"].iterdir():
            f.unlink()
        os.rmdir(w["dir"])

    # -- stepping -----------------------------------------------------------------------------------
    def _lockstep(self) -> None:
        w = self._world
        clock = w["clock"]
        try:
            clock.step_once("step", self._watermarks)
        except Exception as e:
            raise RuntimeError(f"zuav.gym: the vehicle's process failed the step: {e}\n"
                               + "\n".join(w["lines"][-20:])) from None
        clock.k += 1
        clock.t = clock.k * clock.dt
        w["latest"].wait(self._watermarks, MESSAGE_TIMEOUT_S)

    def _msg(self, leaf: str):
        w = self._world
        return w["latest"].msg.get(getattr(keys, leaf)(w["name"], 1))

    def _holding(self) -> bool:
        sp = self._msg("setpoint")
        return sp is not None and sp.armed and sp.mode == MODE_NAMES[HOLD]

    def _obs_bus(self) -> np.ndarray:
        e = self._msg("estimate")
        return _clip(np.concatenate([self.goal - np.asarray(e.pos_enu), e.vel_enu, e.roll_pitch_yaw, e.rates_flu]))

    @property
    def elapsed(self) -> float:
        return self._world["clock"].t - self._t0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        gym.Env.reset(self, seed=seed)
        self._stop()
        self._start(self._scenario(int(self.np_random.integers(0, 2**31 - 1))))
        clock = self._world["clock"]
        while not self._holding():  # as zuav.gym.envs.Flight.until_holding, step for step
            if clock.t > READY_TIMEOUT_S:
                raise RuntimeError("zuav.gym: the vehicle was not holding in the air 60 s into the episode")
            self._lockstep()
        end = clock.t + SETTLE_S
        while clock.t < end - 1e-9:
            self._lockstep()
        self._t0 = clock.t
        self._draw_goal(np.asarray(self._msg("truth").pos_enu, float), options)
        return self._obs_bus(), self._info_bus()

    def _info_bus(self) -> dict:
        tr, e, sp = self._msg("truth"), self._msg("estimate"), self._msg("setpoint")
        pos = np.asarray(tr.pos_enu, float)
        return {"t_s": self.elapsed, "distance_m": self._dist, "true_pos_enu": pos,
                "estimate_error_m": float(np.linalg.norm(np.asarray(e.pos_enu) - pos)),
                "mode": MODE_NAMES.index(sp.mode), "crashed": bool(tr.crashed)}

    def step(self, action):
        if self._world is None:
            raise RuntimeError("BusWaypointEnv: call reset() before step()")
        a = np.clip(np.nan_to_num(np.asarray(action, float).reshape(3)), -1.0, 1.0)
        clock = self._world["clock"]
        self._cmd_seq += 1
        cmd = m.Command(kind="velocity", velocity_enu=[float(x) for x in a * self.scale])
        self._cmd_pub.put(codec.encode(cmd), attachment=codec.pack_stamp(self._cmd_seq, clock.t, "gym/0"))
        self._watermarks[self._cmd_key] = self._cmd_seq  # the vehicle flies it in this step
        for _ in range(self.ticks):
            self._lockstep()
        tr = self._msg("truth")
        d = float(np.linalg.norm(np.asarray(tr.pos_enu, float) - self.goal))
        reward = (self._dist - d) - 0.01
        self._dist = d
        reached = d < self.reach_m
        reward += 10.0 * reached - 50.0 * bool(tr.crashed)
        terminated = reached or bool(tr.crashed)
        truncated = not terminated and self.elapsed >= self.max_episode_s - 1e-9
        return self._obs_bus(), float(reward), terminated, truncated, self._info_bus()

    def close(self) -> None:
        self._stop()
        super().close()

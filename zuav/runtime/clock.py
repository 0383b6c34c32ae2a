"""The simulation clock: lockstep through Zenoh queries, or ticks at wall-clock rate (DESIGN.md §3).

Lockstep: one query on ``zuav/<w>/step/**`` per step fans out to every agent; the clock waits for each
expected agent's reply, merges the watermarks they report, and sends them with the next step. An agent
whose liveliness token disappears, or that does not answer within the step timeout, is handled by the
policy: ``abort`` ends the run with a message naming it, ``drop`` records an event and goes on without it.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from dataclasses import dataclass, field

import zenoh

from zuav.bus import codec, keys
from zuav.bus import messages as m


class ClockError(RuntimeError):
    """The run cannot go on; the message names the agent and the time."""


REALTIME_OVERRUN_S = 0.5  # [D] real-time ticks this far behind the wall clock are reported


@dataclass
class ClockResult:
    steps: int
    sim_time_s: float
    step_wall_s: float
    dropped: list[str] = field(default_factory=list)
    dropped_at: dict[str, float] = field(default_factory=dict)  # agent -> sim time it was dropped


class Clock:
    def __init__(self, session: zenoh.Session, world: str, dt: float, expected: list[str], *,
                 policy: str = "abort", step_timeout_s: float = 10.0, start_timeout_s: float = 60.0,
                 status_period_s: float = 0.5, log=None) -> None:
        if policy not in ("abort", "drop"):
            raise ValueError("policy is 'abort' or 'drop'")
        self.session, self.world, self.dt = session, world, dt
        self.expected = list(dict.fromkeys(expected))
        self.policy, self.step_timeout_s, self.start_timeout_s = policy, step_timeout_s, start_timeout_s
        self.status_period_s = status_period_s
        self.log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
        self.alive: set[str] = set()
        self.gone: set[str] = set()
        self.dropped_at: dict[str, float] = {}
        self._cond = threading.Condition()
        self._live_sub = session.liveliness().declare_subscriber(keys.alive_all(world), self._on_alive, history=True)
        self._status_pub = session.declare_publisher(keys.clock_status(world),
                                                     encoding=zenoh.Encoding(codec.encoding_of(m.ClockStatus)))
        self._event_pub = session.declare_publisher(keys.event(world, "clock"),
                                                    encoding=zenoh.Encoding(codec.encoding_of(m.Event)))
        self._event_seq = -1
        self._querier = session.declare_querier(keys.step_all(world), target=zenoh.QueryTarget.ALL,
                                                consolidation=zenoh.ConsolidationMode.NONE, timeout=step_timeout_s)
        self._tick_pub = session.declare_publisher(keys.clock_tick(world),
                                                   encoding=zenoh.Encoding(codec.encoding_of(m.StepRequest)))
        self._token = session.liveliness().declare_token(keys.alive(world, "clock", "0"))
        self.t = 0.0
        self.k = 0
        self._rtf = 0.0
        self._next_status = 0.0

    def _on_alive(self, sample: zenoh.Sample) -> None:
        agent = keys.agent_of_alive(str(sample.key_expr))
        if agent is None:
            return
        with self._cond:
            if agent == "clock/0":
                return
            if sample.kind == zenoh.SampleKind.PUT:
                self.alive.add(agent)
                self.gone.discard(agent)
            else:
                self.alive.discard(agent)
                self.gone.add(agent)
            self._cond.notify_all()

    def wait_for_agents(self) -> None:
        deadline = time.monotonic() + self.start_timeout_s
        with self._cond:
            while not set(self.expected) <= self.alive:
                left = deadline - time.monotonic()
                if left <= 0:
                    missing = sorted(set(self.expected) - self.alive)
                    raise ClockError(f"agents not on the bus after {self.start_timeout_s:.0f} s: {', '.join(missing)}")
                self._cond.wait(min(left, 0.5))

    def event(self, kind: str, detail: str) -> None:
        self._event_seq += 1
        self._event_pub.put(codec.encode(m.Event(t=self.t, source="clock", kind=kind, detail=detail)),
                            attachment=codec.pack_stamp(self._event_seq, self.t, "clock"))

    def _status(self, state: str, duration: float, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now < self._next_status:
            return
        self._next_status = now + self.status_period_s
        msg = m.ClockStatus(t=self.t, k=self.k, duration=duration, realtime_factor=self._rtf,
                            alive=sorted(self.alive), state=state)
        self._status_pub.put(codec.encode(msg))

    def _query(self, req: m.StepRequest) -> dict[str, m.StepReply]:
        replies: dict[str, m.StepReply] = {}
        for r in self._querier.get(payload=codec.encode(req)):
            if r.ok is None:
                continue
            agent = keys.agent_of_step(str(r.ok.key_expr))
            try:
                rep = codec.decode(r.ok.payload.to_bytes(), m.StepReply)
            except codec.DecodeError as e:
                self.log(f"clock: malformed step reply from {agent}: {e}")
                continue
            if agent is not None:
                replies[agent] = rep
        return replies

    def _lose(self, agent: str, why: str) -> None:
        detail = f"{agent} {why} at t={self.t:.3f} s (step {self.k})"
        if self.policy == "abort":
            self.event("run_aborted", detail)
            raise ClockError(detail)
        self.expected.remove(agent)
        self.dropped_at[agent] = self.t
        self.event("agent_dropped", detail)
        self.log(f"clock: dropped {detail}")

    def step_once(self, phase: str, watermarks: dict[str, int]) -> None:
        req = m.StepRequest(k=self.k, t=self.t, dt=self.dt, phase=phase, watermarks=watermarks)
        replies = self._query(req)
        for agent in list(self.expected):
            rep = replies.get(agent)
            if rep is None:
                with self._cond:
                    gone = agent in self.gone or agent not in self.alive
                self._lose(agent, "left the bus" if gone else f"did not answer within {self.step_timeout_s:.1f} s")
            elif rep.error:
                self._lose(agent, f"failed: {rep.error}")
            else:
                watermarks.update(rep.published)
        # an agent that joined the running world answered: admit it at this step boundary, and say so
        # (the recording then tells where it entered, so the run can be reproduced from it)
        for agent, rep in sorted(replies.items()):
            if agent not in self.expected and agent != "clock/0" and not rep.error and phase == "step":
                self.expected.append(agent)
                watermarks.update(rep.published)
                self.event("agent_admitted", f"{agent} at t={self.t:.3f} s (step {self.k})")
                self.log(f"clock: admitted {agent} at t={self.t:.3f} s (step {self.k})")

    def run_lockstep(self, duration_s: float) -> ClockResult:
        """Step every expected agent to duration_s, then the finish and flush phases."""
        self.wait_for_agents()
        steps = int(round(duration_s / self.dt))
        watermarks: dict[str, int] = {}
        dropped_before = set(self.expected)
        self.event("run_started", f"{len(self.expected)} agents, {steps} steps of {self.dt} s")
        t0 = time.perf_counter()
        for k in range(steps):
            self.k, self.t = k, k * self.dt
            self.step_once("step", watermarks)
            wall = time.perf_counter() - t0
            self._rtf = (k + 1) * self.dt / wall if wall > 0 else 0.0
            self._status("running", duration_s)
        step_wall = time.perf_counter() - t0
        self.k, self.t = steps, steps * self.dt
        self.step_once("finish", watermarks)
        self.event("run_finished", f"{steps} steps")
        self.step_once("flush", watermarks)
        self._status("finished", duration_s, force=True)
        return ClockResult(steps, steps * self.dt, step_wall, sorted(dropped_before - set(self.expected)),
                           dict(self.dropped_at))

    def run_realtime(self, duration_s: float | None, speed: float = 1.0, stop: threading.Event | None = None) -> None:
        """Publish ticks at wall-clock rate (scaled by speed) until duration_s or stop."""
        stop = stop or threading.Event()
        t0 = time.monotonic()
        k = 0
        seq = -1
        behind = False
        while not stop.is_set() and (duration_s is None or k * self.dt < duration_s):
            self.k, self.t = k, k * self.dt
            seq += 1
            self._tick_pub.put(codec.encode(m.StepRequest(k=k, t=self.t, dt=self.dt)),
                               attachment=codec.pack_stamp(seq, self.t, "clock"))
            self._rtf = speed
            self._status("overrun" if behind else "realtime", duration_s or 0.0)
            k += 1
            delay = t0 + k * self.dt / speed - time.monotonic()
            if delay > 0:
                stop.wait(delay)
            # watchdog: the tick loop itself fell behind the wall clock (an overloaded machine)
            lag = -delay * speed
            if lag > REALTIME_OVERRUN_S and not behind:
                behind = True
                self.event("clock_overrun", f"ticks {lag:.2f} s behind the wall clock at t={self.t:.2f} s")
                self.log(f"clock: real time overrun, {lag:.2f} s behind at t={self.t:.2f} s")
            elif lag < 0.5 * REALTIME_OVERRUN_S and behind:
                behind = False
                self.event("clock_caught_up", f"at t={self.t:.2f} s")

    def close(self) -> None:
        for d in (self._token, self._live_sub, self._status_pub, self._event_pub, self._querier, self._tick_pub):
            try:
                d.undeclare()
            except Exception:
                pass


def result_line(res: ClockResult) -> str:
    """The clock's last stdout line, read by `zuav run`."""
    return json.dumps({"clock": "done", "steps": res.steps, "sim_time_s": res.sim_time_s,
                       "step_wall_s": round(res.step_wall_s, 6), "dropped": res.dropped,
                       "dropped_at": {a: round(t, 6) for a, t in res.dropped_at.items()}})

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


class ClockStartError(ClockError):
    """The run could not start: an expected agent never joined."""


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
        self.positions: dict[str, list[float]] = {}  # each vehicle's agent: where it was after the last step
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
        # ticks are never dropped under congestion: an agent steps only the next one in sequence
        self._tick_pub = session.declare_publisher(keys.clock_tick(world),
                                                   encoding=zenoh.Encoding(codec.encoding_of(m.StepRequest)),
                                                   congestion_control=zenoh.CongestionControl.BLOCK)
        self.clock_id = str(session.info.zid())  # agents follow this clock, not whoever sends a step
        self._token = session.liveliness().declare_token(keys.alive(world, "clock", "0"))
        self.t = 0.0
        self.k = 0
        self.k0 = 0  # the step this clock started at (a world taken up where it was)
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
                    raise ClockStartError(f"agents not on the bus after {self.start_timeout_s:.0f} s: {', '.join(missing)}")
                self._cond.wait(min(left, 0.5))

    def resume_step(self, timeout_s: float = 1.0) -> int:
        """The step at which this world is: 0 for a new world, else the step its agents expect next (a
        clock started on a world whose clock stopped takes it up there; the agents follow it once the
        old clock has been silent for a moment, zuav.bus.agent.CLOCK_SILENT_S)."""
        from zuav.bus.tools import agent_states

        try:
            states = agent_states(self.session, self.world, timeout_s)
        except zenoh.ZError:
            return 0
        nxt = [st.next_k for name, st in states.items() if st.steps > 0 and st.next_k > 0 and name != "clock/0"]
        if not nxt:
            return 0
        k = max(nxt)
        self.log(f"clock: this world's agents are at step {k} (t = {k * self.dt:.3f} s); resuming there")
        from zuav.bus.agent import CLOCK_SILENT_S

        time.sleep(CLOCK_SILENT_S + 0.1)  # they follow a new clock once the old one has been silent that long
        return k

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

    def _lose(self, lost: list[tuple[str, str]]) -> None:
        """Agents lost in this step, each with why: abort names every one of them; drop goes on without."""
        details = [f"{agent} {why}" for agent, why in lost]
        where = f"at t={self.t:.3f} s (step {self.k})"
        if self.policy == "abort":
            detail = "; ".join(details) + f" {where}"
            self.event("run_aborted", detail)
            raise ClockError(detail)
        for (agent, _), d in zip(lost, details):
            self.expected.remove(agent)
            self.dropped_at[agent] = self.t
            self.event("agent_dropped", f"{d} {where}")
            self.log(f"clock: dropped {d} {where}")

    def step_once(self, phase: str, watermarks: dict[str, int]) -> None:
        req = m.StepRequest(k=self.k, t=self.t, dt=self.dt, phase=phase, watermarks=watermarks,
                            positions=dict(self.positions), clock=self.clock_id)
        replies = self._query(req)
        lost = []
        self.positions = {}  # only where they are now: a vehicle that did not answer is not handed on
        for agent in list(self.expected):
            rep = replies.get(agent)
            if rep is None:
                with self._cond:
                    gone = agent in self.gone or agent not in self.alive
                lost.append((agent, "left the bus" if gone else f"did not answer within {self.step_timeout_s:.1f} s"))
            elif rep.error:
                lost.append((agent, f"failed: {rep.error}"))
            else:
                watermarks.update(rep.published)
                if rep.position is not None:
                    self.positions[agent] = rep.position
        if lost:
            self._lose(lost)
        # an agent that joined the running world answered: admit it at this step boundary, and say so
        # (the recording then tells where it entered, so the run can be reproduced from it)
        for agent, rep in sorted(replies.items()):
            if agent not in self.expected and agent != "clock/0" and not rep.error and phase == "step":
                self.expected.append(agent)
                watermarks.update(rep.published)
                if rep.position is not None:
                    self.positions[agent] = rep.position
                self.event("agent_admitted", f"{agent} at t={self.t:.3f} s (step {self.k})")
                self.log(f"clock: admitted {agent} at t={self.t:.3f} s (step {self.k})")

    def run_lockstep(self, duration_s: float) -> ClockResult:
        """Step every expected agent to duration_s, then the finish and flush phases."""
        self.wait_for_agents()
        steps = int(round(duration_s / self.dt))
        k0 = self.resume_step()
        watermarks: dict[str, int] = {}
        dropped_before = set(self.expected)
        self.event("run_started" if k0 == 0 else "run_resumed",
                   f"{len(self.expected)} agents, {steps} steps of {self.dt} s" + (f" from step {k0}" if k0 else ""))
        t0 = time.perf_counter()
        for k in range(k0, steps):
            self.k, self.t = k, k * self.dt
            self.step_once("step", watermarks)
            wall = time.perf_counter() - t0
            self._rtf = (k + 1 - k0) * self.dt / wall if wall > 0 else 0.0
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
        k0 = self.k0 = self.resume_step()
        k = k0
        t0 = time.monotonic() - k0 * self.dt / speed
        seq = -1
        behind = False
        while not stop.is_set() and (duration_s is None or k * self.dt < duration_s):
            self.k, self.t = k, k * self.dt
            seq += 1
            self._tick_pub.put(codec.encode(m.StepRequest(k=k, t=self.t, dt=self.dt, clock=self.clock_id)),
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

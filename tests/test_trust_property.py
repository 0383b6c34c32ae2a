"""Issue #16's property: a live lockstep world (router, one UAV, a recorder, the clock; real processes on
127.0.0.1) driven with random puts on random key expressions, wildcards included, and random ticks and
step requests, keeps advancing its time, and no agent dies. Bounded for CI: 25 examples of up to 6 puts.
"""

import json
import threading
import time

import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from procs import Procs, unique_world
from zuav.bus import codec, keys
from zuav.bus import messages as m
from zuav.bus.session import open_session


class World:
    def __init__(self, tmp):
        self.procs = Procs()
        self.world = unique_world("prop")
        scn = tmp / "p.toml"
        scn.write_text(f'name = "{self.world}"\nduration_s = 3000.0\nseed = 3\n'
                       "[[vehicles]]\nid = 1\nstart = [0.0, 0.0, 0.0]\ntakeoff_time_s = 1.0\n"
                       'mission = [[0.0, 8.0, 6.0], [8.0, 8.0, 6.0], [8.0, 0.0, 6.0]]\nmission_end = "hold"\n')
        self.scn = str(scn)
        _, self.ep = self.procs.router()
        self.uav = self.procs.start("uav/1", "uav", "--id", "1", "--scenario", self.scn, "--connect", self.ep)
        self.rec = self.procs.start("recorder", "record", "--scenario", self.scn, "--out", str(tmp / "r.mcap"),
                                    "--connect", self.ep)
        assert self.uav.wait_for_line("joined world", 60) and self.rec.wait_for_line("recording world", 60)
        self.clock = self.procs.start("clock", "clock", "--scenario", self.scn, "--expect", "recorder/0",
                                      "--step-timeout", "30", "--connect", self.ep)
        self.session = open_session([self.ep])
        self.status: list[m.ClockStatus] = []
        self.clock_id = ""
        self._cond = threading.Condition()
        self.session.declare_subscriber(keys.clock_status(self.world), self._on_status)
        self.clock_id = self._learn_clock_id()
        self.wait_t(1.0, 60)

    def _learn_clock_id(self) -> str:
        """The clock's id, as a forger learns it: a queryable of its own under step/ gets the clock's step
        requests (it answers each with an error, so the clock neither waits for it nor admits it)."""
        got = threading.Event()
        ids = []

        def on_query(q):
            with q:
                try:
                    ids.append(codec.decode(q.payload.to_bytes(), m.StepRequest).clock)
                except (codec.DecodeError, AttributeError):
                    pass
                q.reply(keys.step(self.world, "spy", 0),
                        codec.encode(m.StepReply(agent="spy/0", k=-1, error="a spy")))
                got.set()

        qbl = self.session.declare_queryable(keys.step(self.world, "spy", 0), on_query)
        got.wait(60)
        qbl.undeclare()
        assert ids and ids[0], "no step request seen"
        return ids[0]

    def _on_status(self, s):
        if not keys.is_concrete(str(s.key_expr)):
            return
        try:
            msg = codec.decode(s.payload.to_bytes(), m.ClockStatus)
        except codec.DecodeError:
            return
        with self._cond:
            self.status.append(msg)
            self._cond.notify_all()

    def t(self) -> float:
        with self._cond:
            return self.status[-1].t if self.status else 0.0

    def wait_t(self, t_min: float, timeout: float) -> float:
        deadline = time.monotonic() + timeout
        with self._cond:
            while not (self.status and self.status[-1].t > t_min):
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._cond.wait(left)
            t = self.status[-1].t if self.status else 0.0
        assert t > t_min, (f"the world stood still at t = {t:.2f} s\n--- uav:\n{self.uav.output[-3000:]}\n"
                           f"--- clock:\n{self.clock.output[-2000:]}")
        return t

    def alive(self) -> None:
        for p in (self.uav, self.rec, self.clock):
            assert p.p.poll() is None, f"{p.name} died ({p.p.returncode}):\n{p.output[-3000:]}"

    def close(self):
        self.session.close()
        self.procs.cleanup()


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    w = World(tmp_path_factory.mktemp("prop"))
    yield w
    w.close()


CHUNK = st.sampled_from(["uav", "1", "2", "cmd", "truth", "sensor", "gnss", "mavlink", "up", "radio", "x", "air",
                         "rf", "acoustic", "optical", "rid", "clock", "tick", "status", "step", "state", "alive",
                         "event", "attack", "control", "recorder", "0", "*", "**", "1$*", "a-b_c"])
ENCODING = st.sampled_from([codec.encoding_of(m.Command), codec.encoding_of(m.StepRequest),
                            codec.encoding_of(m.RfEmission), codec.encoding_of(m.Event), "application/mavlink2",
                            "text/plain", "application/json"])


def _key(chunks: list[str]) -> str:
    return "/".join(chunks)


@st.composite
def step_requests(draw, world_clock: str):
    k = draw(st.one_of(st.integers(0, 2 ** 62), st.integers(0, 100_000)))
    dt = draw(st.sampled_from([0.04, 0.004, 1.0, 1e-9, 1e6]))
    t = draw(st.one_of(st.just(k * dt), st.floats(0, 1e12, allow_nan=False)))
    clock = draw(st.sampled_from([world_clock, "", "forger"]))
    phase = draw(st.sampled_from(["step", "step", "finish", "flush"]))
    return codec.encode(m.StepRequest(k=k, t=t, dt=dt, phase=phase, clock=clock))


@st.composite
def puts(draw, world: str, clock: str):
    chunks = draw(st.lists(CHUNK, min_size=1, max_size=5))
    key = f"zuav/{world}/" + _key(chunks)
    if "**" in chunks and chunks.count("**") > 1:  # zenoh refuses ** next to ** : keep it a valid expression
        key = f"zuav/{world}/**"
    kind = draw(st.sampled_from(["tick", "step-on-tick-key", "command", "bytes", "event"]))
    if kind == "tick":
        key = draw(st.sampled_from([keys.clock_tick(world), f"zuav/{world}/clock/*", f"zuav/{world}/**"]))
        payload, enc = draw(step_requests(clock)), codec.encoding_of(m.StepRequest)
    elif kind == "step-on-tick-key":
        payload, enc = draw(step_requests(clock)), draw(ENCODING)
    elif kind == "command":
        kindname = draw(st.sampled_from(["takeoff", "goto", "mission", "hold", "land", "rtl", "arm", "disarm",
                                         "terminate", "speed", "flip"]))
        doc = {"kind": kindname, "target_enu": draw(st.lists(st.floats(-1e7, 1e7, allow_nan=False), min_size=3,
                                                             max_size=3)),
               "force": draw(st.booleans())}
        payload, enc = json.dumps(doc).encode(), draw(ENCODING)
    elif kind == "event":
        payload, enc = json.dumps({"t": 0.0, "source": "x", "kind": "y", "detail": "z"}).encode(), draw(ENCODING)
    else:
        payload, enc = draw(st.binary(max_size=300)), draw(ENCODING)
    return key, payload, enc


@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_random_puts_and_ticks_on_random_key_expressions_never_stop_the_world(world, data):
    batch = data.draw(st.lists(puts(world.world, world.clock_id), min_size=1, max_size=6))
    t0 = world.t()
    for key, payload, enc in batch:
        try:
            world.session.put(key, payload, encoding=zenoh.Encoding(enc))
        except zenoh.ZError:
            pass  # an expression zenoh itself refuses never reaches the bus
    world.alive()
    world.wait_t(t0 + 0.2, 30)


def test_after_the_storm_the_world_still_steps_and_every_agent_is_alive(world):
    t = world.wait_t(world.t() + 1.0, 30)
    world.alive()
    assert t > 1.0
    from zuav.bus.tools import agent_states

    st_ = agent_states(world.session, world.world)
    assert st_["uav/1"].state == "stepping" and st_["uav/1"].rejected_messages > 0, st_

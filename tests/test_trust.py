"""Issue #16, the open bus: nothing anyone puts on the bus freezes, jumps or crashes a world. Each test
reproduces one hostile input with real processes on 127.0.0.1 and checks what it now gets.

A real-time world (router, one UAV, a real-time clock, started by hand as a user would) is shared by the
tests of this module in file order; the lockstep ones start their own."""

import json
import signal
import threading
import time

import pytest
import zenoh
from mcap.reader import make_reader

from procs import unique_world
from zuav.bus import codec, keys
from zuav.bus import messages as m
from zuav.bus.session import open_session
from zuav.bus.tools import agent_states

pytestmark = pytest.mark.exclusive  # a real-time world shared by the module

DT = 0.04  # the scenarios' step (25 Hz)


def scenario(path, world: str, duration: float, extra: str = "") -> str:
    path.write_text(f'name = "{world}"\nduration_s = {duration}\nseed = 7\n{extra}'
                    "[[vehicles]]\nid = 1\nstart = [5.0, 0.0, 0.0]\ntakeoff_time_s = 1.0\n"
                    'mission = [[5.0, 6.0, 5.0], [9.0, 6.0, 5.0]]\nmission_end = "hold"\n')
    return str(path)


class Live:
    """A real-time world and a bus session beside it that records vehicle 1's truth."""

    def __init__(self, procs, tmp):
        self.procs = procs
        self.world = unique_world("trust")
        # a weak jammer far away, switched by time only (not by the user)
        jammer = ('[[attackers]]\nid = "far"\nkind = "jammer"\npos = [5000.0, 0.0, 2.0]\neirp_dbm = -90.0\n'
                  "[attackers.activation]\nwindows = [[0.0, 1e6]]\n")
        self.scn = scenario(tmp / "live.toml", self.world, 9999.0, "[geofence]\nmax_altitude_m = 40.0\n" + jammer)
        self.router, self.ep = procs.router()
        self.uav = procs.start("uav/1", "uav", "--id", "1", "--scenario", self.scn, "--connect", self.ep)
        self.jammer = procs.start("jammer/far", "jammer", "--id", "far", "--scenario", self.scn, "--connect", self.ep)
        assert self.uav.wait_for_line("joined world", 60), self.uav.output
        assert self.jammer.wait_for_line("joined world", 60), self.jammer.output
        self.clock = self.start_clock()
        self.session = open_session([self.ep])
        self.truth: list[dict] = []
        self.events: list[dict] = []
        self.ticks: list[m.StepRequest] = []
        self._lock = threading.Lock()
        self.session.declare_subscriber(keys.truth(self.world, 1), self._on_truth)
        self.session.declare_subscriber(keys.event(self.world, "uav/1"), self._on_event)
        self.session.declare_subscriber(keys.clock_tick(self.world), self._on_tick)
        self.wait_for(lambda: self.t() >= 2.0, 60, "the world never reached t = 2 s")

    def start_clock(self):
        return self.procs.start("clock", "clock", "--scenario", self.scn, "--realtime", "--forever", "--connect", self.ep)

    def _on_truth(self, s):
        if not keys.is_concrete(str(s.key_expr)):  # this test's own puts on wildcard expressions
            return
        with self._lock:
            self.truth.append(json.loads(s.payload.to_bytes()))

    def _on_event(self, s):
        if not keys.is_concrete(str(s.key_expr)):
            return
        with self._lock:
            self.events.append(json.loads(s.payload.to_bytes()))

    def _on_tick(self, s):
        if not keys.is_concrete(str(s.key_expr)):
            return
        try:
            req = codec.decode(s.payload.to_bytes(), m.StepRequest)
        except codec.DecodeError:
            return
        with self._lock:
            self.ticks.append(req)

    def t(self) -> float:
        with self._lock:
            return self.truth[-1]["t"] if self.truth else 0.0

    def pos(self) -> list[float]:
        with self._lock:
            return self.truth[-1]["pos_enu"]

    def wait_for(self, cond, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if cond():
                return
            time.sleep(0.05)
        assert cond(), what + "\n" + self.uav.output[-3000:]

    def state(self) -> m.AgentState:
        return agent_states(self.session, self.world, 2.0)["uav/1"]

    def put(self, key: str, payload: bytes, cls=None, encoding: str | None = None) -> None:
        enc = encoding or (codec.encoding_of(cls) if cls is not None else "application/json")
        self.session.put(key, payload, encoding=zenoh.Encoding(enc))

    def advances(self, seconds: float, min_rate: float) -> None:
        """Sim time advances at least min_rate x the wall time over the next `seconds`, without a jump."""
        t0, w0 = self.t(), time.monotonic()
        n0 = len(self.truth)
        time.sleep(seconds)  # a span of wall time is what is measured here, not a condition to wait for
        rate = (self.t() - t0) / (time.monotonic() - w0)
        assert rate >= min_rate, f"the world advanced at {rate:.2f} sim s per wall s\n{self.uav.output[-2000:]}"
        with self._lock:
            ts = [r["t"] for r in self.truth[n0 - 1:]]
        jumps = [b - a for a, b in zip(ts, ts[1:])]
        assert max(jumps) <= 1.0 + 1e-6, f"the vehicle's time jumped by {max(jumps):.3g} s"

    def close(self):
        self.session.close()


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    from procs import Procs

    procs = Procs()
    try:
        w = Live(procs, tmp_path_factory.mktemp("trust"))
        yield w
        w.close()
    finally:
        procs.cleanup()


def test_forged_ticks_neither_freeze_nor_jump_the_world(live):
    """k = 2**62 used to freeze every agent for good; t = now + 100 jumped vehicles ahead."""
    live.wait_for(lambda: live.ticks, 10, "no tick heard")
    real = live.ticks[-1].clock
    t_now = live.t()
    k_far = 2 ** 62
    k_ahead = int(round((t_now + 100.0) / DT))
    forged = [m.StepRequest(k=k_far, t=k_far * DT, dt=DT, clock=real),
              m.StepRequest(k=k_far, t=k_far * DT, dt=DT),
              m.StepRequest(k=k_ahead, t=k_ahead * DT, dt=DT, clock=real),
              m.StepRequest(k=k_ahead, t=t_now + 0.5, dt=DT, clock=real),  # t is not k*dt
              m.StepRequest(k=live.ticks[-1].k + 1, t=(live.ticks[-1].k + 1) * DT, dt=DT, clock="forger")]
    for req in forged:
        live.put(keys.clock_tick(live.world), codec.encode(req), m.StepRequest)
    # and the same on wildcard expressions that intersect the tick key
    live.put(f"zuav/{live.world}/clock/*", codec.encode(forged[0]), m.StepRequest)
    live.advances(2.0, 0.7)
    assert live.t() < t_now + 10.0
    st = live.state()
    assert st.state in ("stepping", "lagging") and st.rejected_messages >= 1, st
    assert "refused tick" in live.uav.output or "refused step" in live.uav.output
    live.wait_for(lambda: any(e["kind"] == "input_rejected" and "clock/tick" in e["detail"] for e in live.events),
                  10, "no input_rejected event for the forged ticks")


def test_a_one_message_recording_of_a_tick_replayed_onto_the_world_changes_nothing(live, tmp_path):
    from mcap.writer import Writer

    path = tmp_path / "tick.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("zuav.StepRequest", "jsonschema", json.dumps(codec.json_schema(m.StepRequest)).encode())
        key = keys.clock_tick(live.world)
        cid = w.register_channel(key, "json", sid, {"zenoh_key": key, "zenoh_encoding": codec.encoding_of(m.StepRequest),
                                                    "publisher": "clock"})
        req = m.StepRequest(k=2 ** 62, t=2 ** 62 * DT, dt=DT)
        w.add_message(cid, log_time=0, data=codec.encode(req), publish_time=0)
        w.finish()
    res = live.procs.start("replay", "replay", str(path), "--connect", live.ep)
    assert res.wait(60) == 0, res.output
    assert "control plane" in res.output and "replayed 0 messages" in res.output
    live.advances(2.0, 0.7)


def test_puts_on_wildcard_keys_are_dropped_and_the_vehicle_keeps_flying(live):
    goto = json.dumps({"kind": "goto", "target_enu": [5.0, 6.0, 30.0]}).encode()
    for expr in (f"zuav/{live.world}/uav/1/**", f"zuav/{live.world}/**", f"zuav/{live.world}/uav/*/cmd",
                 f"zuav/{live.world}/uav/1$*/cmd"):
        live.put(expr, goto, m.Command)
    live.advances(2.0, 0.7)
    assert "wildcards names no key" in live.uav.output
    assert live.pos()[2] < 10.0  # none of them was flown


def test_a_flood_of_valid_gotos_costs_nothing_and_a_later_goto_is_flown(live):
    """1,000 gotos/s for 10 s used to freeze a vehicle (0.04 s of sim time advanced)."""
    key = keys.cmd(live.world, 1)
    stop = threading.Event()
    sent = [0]

    def flood():
        pub = live.session.declare_publisher(key, encoding=zenoh.Encoding(codec.encoding_of(m.Command)))
        i = 0
        while not stop.is_set() and sent[0] < 4000:  # bounded: at most 4 s at 1,000 per second
            t0 = time.monotonic()
            for _ in range(100):
                i += 1
                pub.put(codec.encode(m.Command(kind="goto", target_enu=[5.0 + (i % 7), 6.0, 5.0 + (i % 5)])))
                sent[0] += 1
            stop.wait(max(0.0, 0.1 - (time.monotonic() - t0)))
        pub.undeclare()

    th = threading.Thread(target=flood, daemon=True)
    th.start()
    try:
        live.advances(3.0, 0.6)
    finally:
        stop.set()
        th.join(10)
    assert sent[0] >= 2000
    live.put(key, codec.encode(m.Command(kind="goto", target_enu=[-10.0, 6.0, 8.0])), m.Command)
    live.wait_for(lambda: abs(live.pos()[0] + 10.0) < 1.5 and abs(live.pos()[2] - 8.0) < 1.5, 40,
                  "the goto after the flood was not flown")
    assert live.state().rejected_messages > 0


def test_thousands_of_distinct_rf_emitters_leave_the_vehicle_at_real_time(live):
    """1,000 distinct air/rf/* keys used to drop vehicles to ~0.1 sim s/s; 5,000 to a standstill."""
    t = live.t()
    pub = 0
    for i in range(5000):
        msg = m.RfEmission(t=t, emitter=f"e{i}", kind="noise_jammer", active=True, pos_enu=[1000.0 + i, 0.0, 0.0],
                           eirp_dbm=-100.0, center_hz=1575.42e6, bandwidth_hz=2.046e6)
        live.put(keys.air(live.world, "rf", f"e{i}"), codec.encode(msg), m.RfEmission)
        pub += 1
    live.advances(2.5, 0.7)
    assert "are not considered" in live.uav.output


def test_terminate_on_the_bus_needs_force_and_an_unforced_one_is_refused(live):
    """{"kind": "terminate"} used to drop a drone from 15 m."""
    live.wait_for(lambda: live.pos()[2] > 3.0, 30, "the vehicle is not in the air")
    live.put(keys.cmd(live.world, 1), b'{"kind": "terminate"}', m.Command)
    live.put(keys.cmd(live.world, 1), b'{"kind": "disarm"}', m.Command)
    live.wait_for(lambda: any(e["kind"] == "command_rejected" and "terminate" in e["detail"] for e in live.events),
                  10, "no command_rejected for terminate")
    live.advances(2.0, 0.7)
    assert live.pos()[2] > 3.0
    assert any(e["kind"] == "command_rejected" and "disarm in the air" in e["detail"] for e in live.events)


def test_the_scenarios_geofence_is_the_vehicles(live):
    """[geofence] max_altitude_m = 40 was ignored: a goto to z = 60 was flown to 60.2 m."""
    live.put(keys.cmd(live.world, 1), codec.encode(m.Command(kind="goto", target_enu=[5.0, 6.0, 60.0])), m.Command)
    live.wait_for(lambda: any(e["kind"] == "command_rejected" and "above the geofence (40 m)" in e["detail"]
                              for e in live.events), 10, "the goto to 60 m was not refused")
    live.advances(2.0, 0.7)
    assert live.pos()[2] < 20.0


def test_a_second_uav_with_a_taken_id_is_refused(live):
    dup = live.procs.start("uav/1-again", "uav", "--id", "1", "--scenario", live.scn, "--connect", live.ep)
    assert dup.wait(90) == 2, dup.output
    assert "uav/1 is already in world" in dup.output
    live.advances(1.0, 0.7)


def test_zuav_cmd_flies_a_drone_and_says_when_it_refuses(live):
    """Nobody has to write a Zenoh script to fly a drone: `zuav cmd` sends a zuav.Command with its
    encoding and says whether the vehicle refused it."""
    base = ["--world", live.world, "--id", "1", "--connect", live.ep]
    no = live.procs.start("cmd", "cmd", "goto", "5", "6", "60", *base)
    assert no.wait(30) == 1 and "above the geofence (40 m)" in no.output, no.output
    bad = live.procs.start("cmd", "cmd", "goto", "5", "6", *base)
    assert bad.wait(30) == 2 and "needs X Y Z" in bad.output, bad.output
    ok = live.procs.start("cmd", "cmd", "goto", "-4", "10", "9", *base)
    assert ok.wait(30) == 0, ok.output
    assert '"kind":"goto"' in ok.output and "uav/1/cmd" in ok.output
    live.wait_for(lambda: abs(live.pos()[0] + 4.0) < 1.5 and abs(live.pos()[2] - 9.0) < 1.5, 40,
                  "the goto sent with zuav cmd was not flown")


def test_zuav_attack_on_an_attacker_that_is_not_user_switchable_says_so(live):
    """It used to answer success and do nothing."""
    p = live.procs.start("attack", "attack", "far", "on", "--world", live.world, "--connect", live.ep)
    assert p.wait(30) == 2, p.output
    assert "not user-switchable" in p.output


def test_a_restarted_clock_is_taken_up_where_the_world_is(live):
    """Agents that had stepped used to ignore a restarted clock's ticks for good."""
    assert live.clock.stop() == 0, live.clock.output
    t_stopped = live.t()
    time.sleep(0.5)  # the world stands still without a clock: no sample comes (checked next)
    assert live.t() == t_stopped
    live.clock = live.start_clock()
    assert live.clock.wait_for_line("resuming there", 30), live.clock.output
    live.wait_for(lambda: live.t() > t_stopped + 2.0, 30, "the vehicle did not follow the restarted clock")
    assert "now following clock" in live.uav.output
    with live._lock:
        ts = [r["t"] for r in live.truth if r["t"] >= t_stopped - 1.0]
    assert max(b - a for a, b in zip(ts, ts[1:])) <= 1.0 + 1e-6  # taken up where it was, not from 0 or ahead


# -- lockstep ----------------------------------------------------------------------------------------
def test_a_wildcard_put_before_a_lockstep_run_is_dropped_and_the_run_ends_well(procs, tmp_path):
    """One put of a valid command on zuav/<w>/uav/1/** used to end a lockstep run with exit 3."""
    world = unique_world("wild")
    scn = scenario(tmp_path / "w.toml", world, 15.0)
    _, ep = procs.router()
    rec = procs.start("recorder", "record", "--scenario", scn, "--out", str(tmp_path / "r.mcap"), "--connect", ep)
    uav = procs.start("uav/1", "uav", "--id", "1", "--scenario", scn, "--connect", ep)
    assert uav.wait_for_line("joined world", 60) and rec.wait_for_line("recording world", 60)
    s = open_session([ep])
    goto = json.dumps({"kind": "goto", "target_enu": [1.0, 1.0, 10.0]}).encode()
    for expr in (f"zuav/{world}/uav/1/**", f"zuav/{world}/**"):
        s.put(expr, goto, encoding=zenoh.Encoding(codec.encoding_of(m.Command)))
    clock = procs.start("clock", "clock", "--scenario", scn, "--expect", "recorder/0", "--connect", ep)
    assert clock.wait(120) == 0, clock.output + uav.output
    s.close()
    assert uav.stop() == 0 and rec.stop() == 0
    with open(tmp_path / "r.mcap", "rb") as f:
        r = make_reader(f)
        topics = {c.topic for c in r.get_summary().channels.values()}
        summary = [json.loads(msg.data) for _, c, msg in r.iter_messages() if c.topic.endswith("uav/1/summary")][0]
    assert not any("*" in t for t in topics)  # the recorder dropped them too
    assert summary["rejected_messages"] >= 2 and summary["mission_complete"]


def test_a_forged_step_query_from_another_clock_is_refused(procs, tmp_path):
    world = unique_world("fstep")
    scn = scenario(tmp_path / "q.toml", world, 4.0)
    _, ep = procs.router()
    uav = procs.start("uav/1", "uav", "--id", "1", "--scenario", scn, "--connect", ep)
    assert uav.wait_for_line("joined world", 60)
    clock = procs.start("clock", "clock", "--scenario", scn, "--connect", ep)
    s = open_session([ep])
    try:
        # once the clock steps, a query of another clock is answered with an error and not stepped
        deadline = time.monotonic() + 60
        replies = []
        while time.monotonic() < deadline:
            st = agent_states(s, world, 1.0).get("uav/1")
            if st is not None and st.steps > 5:
                req = m.StepRequest(k=st.next_k, t=st.next_k * DT, dt=DT, clock="forger")
                replies = [codec.decode(r.ok.payload.to_bytes(), m.StepReply)
                           for r in s.get(keys.step(world, "uav", 1), payload=codec.encode(req), timeout=5.0)
                           if r.ok is not None]
                break
            time.sleep(0.05)
        assert replies and "refused step" in replies[0].error and "follows clock" in replies[0].error, replies
        assert clock.wait(120) == 0, clock.output + uav.output
    finally:
        s.close()
    assert uav.stop() == 0


def test_a_uav_admitted_late_does_not_make_a_complete_run_exit_1(tmp_path):
    import subprocess
    import sys

    from conftest import stop_orchestrator
    from procs import ProcessTree

    world = unique_world("late")
    scn = scenario(tmp_path / "l.toml", world, 80.0)  # long enough (~8 s of wall time) for a late process to join
    p = subprocess.Popen([sys.executable, "-m", "zuav.cli", "run", scn, "--out", str(tmp_path / "o"), "--no-progress"],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    p.tree = ProcessTree(p.pid)
    lines: list[str] = []
    threading.Thread(target=lambda: [lines.append(x) for x in p.stdout], daemon=True).start()
    late = None
    try:
        deadline = time.monotonic() + 60
        ep = None
        while time.monotonic() < deadline and ep is None:
            for x in lines:
                if "listening on" in x and "tcp/127.0.0.1:" in x:
                    ep = "tcp/" + x.split("tcp/")[1].split()[0].rstrip(",")
            time.sleep(0.05)
        assert ep, "".join(lines)
        late = subprocess.Popen([sys.executable, "-m", "zuav.cli", "uav", "--id", "9", "--world", world, "--connect", ep],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
        assert p.wait(180) == 0, "".join(lines)
    finally:
        if late is not None and late.poll() is None:
            late.send_signal(signal.SIGTERM)
            late.wait(20)
        stop_orchestrator(p)
    text = "".join(lines)
    assert "admitted uav/9" in text, text

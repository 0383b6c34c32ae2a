"""The bus shell every agent process shares.

An agent owns a Zenoh session and declares, in one place: its liveliness token, its publishers, its
subscriptions and its step queryable. Lockstep (DESIGN.md §3): a step request carries watermarks, the
sequence number of the last message published on each key before this step; the agent waits until it
has received every message up to those watermarks on the keys it listens to, then computes step k
(inputs of step k-1 are consumed in step k), then replies with its own watermarks.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from dataclasses import dataclass
from typing import Callable

import msgspec
import zenoh

from zuav.bus import codec, keys
from zuav.bus.messages import AgentState, Event, StepReply, StepRequest
from zuav.bus.session import BusError



@dataclass(frozen=True)
class Received:
    """A sample as a handler sees it: its key, the validated message (None for raw keys), the original
    payload bytes, its encoding and its stamp (publisher, sequence number, sim time) if it had one."""

    key: str
    msg: object
    payload: bytes
    encoding: str
    stamp: "codec.Stamp | None"


Handler = Callable[[Received], None]


class AgentConflict(BusError):
    """An agent of this kind and id already lives in the world."""


DUPLICATE_CHECK_S = 2.0  # [D] how long a starting agent asks the bus whether its name is taken

CLOCK_SILENT_S = 2.0  # [D] a clock unheard this long may be followed by another that continues its steps
MAX_TICK_GAP_S = 1.0  # [D] real time: missed ticks up to this much sim time are caught up in one go
MAX_SIM_TIME_S = 1e9  # [D] no run is longer (about 32 years); a step beyond is refused
_STEP_REPLY_ENCODING = zenoh.Encoding(codec.encoding_of(StepReply))


class BusAgent:
    def __init__(self, session: zenoh.Session, world: str, kind: str, ident: str | int,
                 *, wait_timeout_s: float = 30.0) -> None:
        self.session = session
        self.world = world
        self.kind = kind
        self.ident = str(ident)
        self.name = f"{kind}/{ident}"
        self.wait_timeout_s = wait_timeout_s
        self.rejections = codec.Rejections(self.name, on_first=self._note_rejection)
        self._rejection_events: list[tuple[str, str]] = []  # published at the end of the next step
        self.stopped = threading.Event()
        self.world_ended = threading.Event()  # its clock finished the lockstep run (the flush phase)
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._seq: dict[str, int] = {}
        self._received: dict[str, int] = {}
        self._cond = threading.Condition()
        self._listen: list[zenoh.KeyExpr] = []
        self._match: dict[str, bool] = {}
        # wait_for: the watermarked keys this agent waits on, kept while the requests name the same keys
        # (the signature: how many keys are watermarked, how many this agent publishes and listens to)
        self._need_of: tuple[tuple[int, int, int], set[str], list[str]] | None = None
        self._step_lock = threading.Lock()
        self._last_k = -1
        self._clock: str | None = None  # the clock this agent follows (its session id), from its first step
        self._clock_heard = 0.0  # monotonic time of that clock's last request stepped here
        self._ahead: tuple[str, int] | None = None  # the last tick refused for jumping too far ahead
        self._mode: str | None = None  # "lockstep" or "realtime": how the clock it follows steps it
        self._notices: list[tuple[str, str]] = []  # (kind, detail) events about the clock, published in a step
        self._decls: list = []
        self._token = None
        # the world's lockstep step; a request with another dt is refused (nobody may jump an agent)
        self.step_dt: float | None = None
        self.state = "joining"  # joining, stepping, lagging, failed (zuav status shows it)
        self.state_detail = ""
        self.steps = 0
        self.realtime = False  # the step being computed came from a real-time tick (may catch up)
        self.user_switch = False  # an attacker that `zuav attack ID on|off` may switch

    # -- publishing ----------------------------------------------------------------------------
    def _publisher(self, key: str, encoding: str) -> zenoh.Publisher:
        pub = self._pubs.get(key)
        if pub is None:
            pub = self.session.declare_publisher(key, encoding=zenoh.Encoding(encoding),
                                                 congestion_control=zenoh.CongestionControl.BLOCK)
            self._pubs[key] = pub
        return pub

    def publish(self, key: str, msg: msgspec.Struct, t: float) -> None:
        self.publish_raw(key, codec.encode(msg), codec.encoding_of(type(msg)), t)

    def publish_raw(self, key: str, payload: bytes, encoding: str, t: float) -> None:
        seq = self._seq.get(key, -1) + 1
        self._publisher(key, encoding).put(payload, attachment=codec.pack_stamp(seq, t, self.name))
        self._seq[key] = seq

    # -- subscribing -----------------------------------------------------------------------------
    def subscribe(self, expr: str, handler: Handler, *, validate: bool = True) -> None:
        """Call handler(Received) for each valid sample on expr.

        With validate, a payload whose key has a known type is decoded and checked; a malformed one
        is counted, reported once per key, and dropped.
        """

        def on_sample(sample: zenoh.Sample) -> None:
            key = str(sample.key_expr)
            stamp = codec.unpack_stamp(sample.attachment.to_bytes() if sample.attachment is not None else None)
            try:
                deliver(sample, key, stamp)
            finally:  # only once the handler has it may a step waiting for it go on (a rejected one counts too)
                if stamp is not None:
                    with self._cond:
                        if stamp.seq > self._received.get(key, -1):
                            self._received[key] = stamp.seq
                        self._cond.notify_all()

        def deliver(sample: zenoh.Sample, key: str, stamp) -> None:
            if sample.kind != zenoh.SampleKind.PUT:
                return
            if not keys.is_concrete(key):
                # a put on a key expression (zuav/w/uav/1/**) reaches every subscriber it intersects, with
                # that expression as its key: it names no one key, so no type can be checked against it
                self.rejections.reject(key, "a put on a key expression with wildcards names no key; dropped")
                return
            payload = sample.payload.to_bytes()
            enc = str(sample.encoding)
            msg = None
            if validate:
                try:
                    msg = codec.decode_for_key(key, payload, enc)
                except codec.DecodeError as e:
                    self.rejections.reject(key, str(e))
                    return
            try:
                handler(Received(key, msg, payload, enc, stamp))
            except Exception as e:  # a handler bug must not take the subscription down
                self.rejections.reject(key, f"handler failed: {type(e).__name__}: {e}")

        self._listen.append(zenoh.KeyExpr(expr))
        self._match.clear()  # a key judged not listened to may be now
        self._decls.append(self.session.declare_subscriber(expr, on_sample))

    def _listens(self, key: str) -> bool:
        hit = self._match.get(key)
        if hit is None:
            k = zenoh.KeyExpr(key)
            hit = self._match[key] = any(e.intersects(k) for e in self._listen)
        return hit

    def wait_for(self, watermarks: dict[str, int], timeout_s: float) -> list[str]:
        """Block until every listened-to key has reached its watermark; return the keys still short."""
        sig = (len(watermarks), len(self._seq), len(self._listen))
        cached = self._need_of
        if cached is None or cached[0] != sig or watermarks.keys() != cached[1]:
            # a request names every key every stepped agent published (at 50 UAV processes ~600): which
            # of them this agent listens to is worked out again only when that set changes
            cached = self._need_of = (sig, set(watermarks),
                                      [k for k in watermarks if k not in self._seq and self._listens(k)])
        need = {k: watermarks[k] for k in cached[2]}
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                short = [k for k, s in need.items() if self._received.get(k, -1) < s]
                left = deadline - time.monotonic()
                if not short or left <= 0 or self.stopped.is_set():  # closing: do not hold the step up
                    return short
                self._cond.wait(min(left, 0.5))

    # -- lockstep and real time ------------------------------------------------------------------
    def start(self) -> None:
        """Declare the step queryable, the real-time tick subscription and the liveliness token
        (call after subscribing). An agent of the same name already in the world is refused."""
        self._refuse_duplicate()
        self._step_key = keys.step(self.world, self.kind, self.ident)
        self._decls.append(self.session.declare_queryable(self._step_key, self._on_query))
        self._decls.append(self.session.declare_subscriber(keys.clock_tick(self.world), self._on_tick))
        self._decls.append(self.session.declare_queryable(keys.state(self.world, self.kind, self.ident),
                                                          self._on_state_query))
        # last: whoever sees this agent alive may step it at once
        self._token = self.session.liveliness().declare_token(keys.alive(self.world, self.kind, self.ident))

    def _refuse_duplicate(self) -> None:
        token = keys.alive(self.world, self.kind, self.ident)
        try:
            replies = list(self.session.liveliness().get(token, timeout=DUPLICATE_CHECK_S))
        except zenoh.ZError:
            return
        if any(r.ok is not None for r in replies):
            raise AgentConflict(f"{self.name} is already in world {self.world!r} (its liveliness token {token} is on "
                                "the bus): two agents may not share a name; give this one another --id, or stop "
                                "the other first")

    @property
    def sim_time(self) -> float:
        """This agent's simulation time (agents with a clock of their own override it)."""
        return 0.0

    def _on_state_query(self, query: zenoh.Query) -> None:
        with query:
            state, detail = self.state, self.state_detail
            quiet = time.monotonic() - self._clock_heard
            if self.realtime and state in ("stepping", "lagging") and quiet > CLOCK_SILENT_S:
                state, detail = "waiting", f"no tick stepped for {quiet:.1f} s ({self.rejections.total} inputs refused)"
            msg = AgentState(agent=self.name, state=state, t=self.sim_time, steps=self.steps,
                             detail=detail, rejected_messages=self.rejections.total, next_k=self._last_k + 1,
                             user_switch=self.user_switch)
            query.reply(keys.state(self.world, self.kind, self.ident), codec.encode(msg),
                        encoding=zenoh.Encoding(codec.encoding_of(AgentState)))

    def _note_rejection(self, key: str, reason: str) -> None:
        with self._cond:
            self._rejection_events.append((key, reason))

    def _publish_rejection_events(self, t: float) -> None:
        """The first rejection on each key becomes an ``input_rejected`` event, published inside a step
        (never from a subscriber's thread, so a step's messages stay in order)."""
        with self._cond:
            pending, self._rejection_events = self._rejection_events, []
            notices, self._notices = self._notices, []
        for kind, detail in notices:
            self.publish(keys.event(self.world, self.name), Event(t=t, source=self.name, kind=kind, detail=detail[:500]), t)
        for key, reason in pending:
            self.publish(keys.event(self.world, self.name),
                         Event(t=t, source=self.name, kind="input_rejected", detail=f"{key}: {reason}"[:500]), t)

    def _stepped(self, error: str) -> None:
        self.steps += error == ""
        if error:
            self.state, self.state_detail = "failed", error
        elif self.state in ("joining", "failed"):
            self.state, self.state_detail = "stepping", ""

    def _reply(self, query: zenoh.Query, reply: StepReply) -> None:
        query.reply(self._step_key, codec.encode(reply), encoding=_STEP_REPLY_ENCODING)

    def _on_query(self, query: zenoh.Query) -> None:
        with query:
            key = str(query.key_expr)
            try:
                payload = query.payload.to_bytes() if query.payload is not None else b""
                req = codec.decode(payload, StepRequest)
            except codec.DecodeError as e:
                self.rejections.reject(key, f"step request: {e}")
                self._reply(query, StepReply(agent=self.name, k=-1, error=f"malformed step request: {e}"))
                return
            with self._step_lock:  # a request that is not this agent's clock's next step is refused first
                bad = self._invalid_step(req) or self._foreign_clock(req) or self._other_mode(tick=False)
            if bad:
                self.rejections.reject(key, bad)
                self._reply(query, StepReply(agent=self.name, k=req.k, error=bad))
                return
            short = self.wait_for(req.watermarks, self.wait_timeout_s)
            if short:
                self._reply(query, StepReply(agent=self.name, k=req.k, error=(
                    f"waited {self.wait_timeout_s:.0f} s for messages on {', '.join(sorted(short)[:3])}")))
                return
            error = ""
            with self._step_lock:
                bad = self._invalid_step(req) or self._foreign_clock(req)
                if bad:
                    self.rejections.reject(key, bad)
                    error = bad
                elif req.phase == "step" and req.k == self._last_k:
                    pass  # the same request again: already done, answer as before
                elif req.phase == "step" and self._last_k >= 0 and req.k != self._last_k + 1:
                    error = (f"out of step: asked for step {req.k} but the last step here was {self._last_k} "
                             "(is another clock running on this world?)")
                    self.rejections.reject(key, error)
                else:
                    self.realtime = False
                    self._follow(req)
                    try:
                        self.on_step(req)
                    except Exception as e:
                        error = f"step {req.k} failed: {type(e).__name__}: {e}"
                    if req.phase == "step":
                        self._last_k = req.k
                        self._stepped(error)
                        self._publish_rejection_events(req.t + req.dt)
            self._reply(query, StepReply(agent=self.name, k=req.k, published=dict(self._seq), error=error,
                                         position=None if error else self.step_position()))
            if req.phase == "flush" and not error:
                self.world_ended.set()  # the lockstep run is over: an agent started by hand leaves now

    def _invalid_step(self, req: StepRequest) -> str:
        """Why a step request does not fit this world's time grid ("" if it does): its dt must be the
        world's and its t must be k·dt, so nobody can move an agent to another time than its step's."""
        if req.t > MAX_SIM_TIME_S:
            return f"refused step {req.k}: t = {req.t:.6g} s is beyond any run ({MAX_SIM_TIME_S:.0e} s)"
        if self.step_dt is None:
            return ""
        if req.phase == "step" and abs(req.dt - self.step_dt) > 1e-9:
            return f"refused step {req.k}: dt = {req.dt} s, but this world steps by {self.step_dt} s"
        if abs(req.t - req.k * self.step_dt) > 1e-9 * max(1.0, req.t):
            return (f"refused step {req.k}: t = {req.t:.6f} s, but step {req.k} of this world starts at "
                    f"{req.k * self.step_dt:.6f} s")
        return ""

    def _foreign_clock(self, req: StepRequest, tick: bool = False) -> str:
        """Why a request does not come from the clock this agent follows ("" if it does, or if it comes
        from a new clock that takes the world up where it is, the old one silent for CLOCK_SILENT_S: a
        step request must then be the next step, a tick at most the ticks of the silence later)."""
        if self._clock is None or req.clock == self._clock:
            return ""
        silent = time.monotonic() - self._clock_heard
        if silent < CLOCK_SILENT_S:
            return (f"refused step {req.k} from clock {req.clock[:12] or '(none)'}: this agent follows clock "
                    f"{self._clock[:12]}, heard {silent:.1f} s ago")
        if req.phase != "step" or self._last_k < 0:
            return ""
        nxt = self._last_k + 1
        if tick:
            limit = int(round((silent + MAX_TICK_GAP_S) / (self.step_dt or req.dt)))
            ok = nxt <= req.k <= self._last_k + max(1, limit)
        else:
            ok = req.k == nxt
        if ok:
            return ""
        return (f"refused step {req.k} from a new clock {req.clock[:12] or '(none)'}: this world's next step is "
                f"{nxt} (t = {nxt * (self.step_dt or 0.0):.3f} s); a restarted `zuav clock` takes the world up "
                "there by itself")

    def _other_mode(self, tick: bool) -> str:
        """A world steps in lockstep (queries) or in real time (ticks), not both: while the clock this agent
        follows is heard, a request of the other kind is refused (a forged tick in a lockstep world would
        step it without its inputs)."""
        if self._mode is None or self._mode == ("realtime" if tick else "lockstep"):
            return ""
        if time.monotonic() - self._clock_heard >= CLOCK_SILENT_S:
            return ""
        return (f"refused a {'tick' if tick else 'step query'}: this world steps "
                f"{'in lockstep' if self._mode == 'lockstep' else 'in real time'}")

    def _follow(self, req: StepRequest) -> None:
        """This request is being stepped: its clock is the one this agent follows (a new one says so)."""
        if self._clock is not None and req.clock != self._clock:
            detail = (f"now following clock {req.clock[:12] or '(none)'} from step {req.k} (t = {req.t:.3f} s); "
                      f"clock {self._clock[:12]} was silent")
            self._notices.append(("clock_changed", detail))
            print(f"zuav {self.name}: {detail}", file=sys.stderr, flush=True)
        self._clock = req.clock
        self._clock_heard = time.monotonic()
        self._mode = "realtime" if self.realtime else "lockstep"

    def _on_tick(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if not keys.is_concrete(key):
            self.rejections.reject(key, "a put on a key expression with wildcards names no key; dropped")
            return
        try:
            req = codec.decode(sample.payload.to_bytes(), StepRequest)
        except codec.DecodeError as e:
            self.rejections.reject(key, str(e))
            return
        with self._step_lock:
            bad = self._invalid_step(req) or self._foreign_clock(req, tick=True) or self._other_mode(tick=True)
            if not bad and (self._clock is None or req.clock == self._clock):
                bad = self._tick_out_of_sequence(req)
            if bad:
                self.rejections.reject(key, bad)
                return
            if req.phase != "step":
                return
            self.realtime = True
            self._follow(req)
            self._ahead = None
            error = ""
            try:
                self.on_step(req)
            except Exception as e:  # a tick that fails is reported; the next one is stepped
                error = f"step {req.k} failed: {type(e).__name__}: {e}"
                self.rejections.reject(key, error)
            self._last_k = req.k
            self._stepped(error)
            self._publish_rejection_events(req.t + req.dt)

    def _tick_out_of_sequence(self, req: StepRequest) -> str:
        """Real time: only the next tick (or one a few missed ticks later, up to MAX_TICK_GAP_S) is
        stepped. A tick that jumps further ahead is refused; if the clock this agent follows really went on
        from there (its next tick continues the jump and nothing was stepped for CLOCK_SILENT_S), the
        agent takes it up and catches up in bounded pieces."""
        if self._last_k < 0:
            return ""  # joining: the world's time is where the clock is
        if req.k <= self._last_k:
            return f"refused tick {req.k}: this agent has already stepped {self._last_k}"
        gap = req.k - self._last_k
        limit = max(1, int(round(MAX_TICK_GAP_S / (self.step_dt or req.dt))))
        if gap <= limit:
            return ""
        prev, self._ahead = self._ahead, (req.clock, req.k)
        if (prev is not None and prev == (req.clock, req.k - 1) and req.clock == self._clock
                and time.monotonic() - self._clock_heard >= CLOCK_SILENT_S):
            self._notices.append(("clock_resynced", f"the clock jumped from step {self._last_k} to {req.k}"))
            return ""
        return (f"refused tick {req.k}: {gap} steps after the last one stepped here ({self._last_k}); "
                f"at most {limit} may be caught up")

    def step_position(self) -> list[float] | None:
        """Where this agent's body is after its step, for the clock to hand the others (a vehicle's agent
        says; StepRequest.positions)."""
        return None

    def on_step(self, req: StepRequest) -> None:  # pragma: no cover - every agent overrides it
        raise NotImplementedError

    # -- lifetime --------------------------------------------------------------------------------
    def close(self) -> None:
        self.stopped.set()
        with self._cond:
            self._cond.notify_all()  # a step waiting for messages gives up now
        for d in self._decls:
            try:
                d.undeclare()
            except Exception:
                pass
        self._decls.clear()
        if self._token is not None:
            try:
                self._token.undeclare()
            except Exception:
                pass
            self._token = None


def run_until_signalled(agent: BusAgent, extra_stop: threading.Event | None = None) -> None:
    """Block the main thread until SIGINT/SIGTERM (or the agent stops itself)."""

    def stop(signum, frame):
        agent.stopped.set()

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    while not agent.stopped.wait(0.2):
        if extra_stop is not None and extra_stop.is_set():
            break

"""The bus shell every agent process shares.

An agent owns a Zenoh session and declares, in one place: its liveliness token, its publishers, its
subscriptions and its step queryable. Lockstep (DESIGN.md §3): a step request carries watermarks, the
sequence number of the last message published on each key before this step; the agent waits until it
has received every message up to those watermarks on the keys it listens to, then computes step k
(inputs of step k-1 are consumed in step k), then replies with its own watermarks.
"""

from __future__ import annotations

import signal
import threading
import time
from dataclasses import dataclass
from typing import Callable

import msgspec
import zenoh

from zuav.bus import codec, keys
from zuav.bus.messages import AgentState, Event, StepReply, StepRequest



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
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._seq: dict[str, int] = {}
        self._received: dict[str, int] = {}
        self._cond = threading.Condition()
        self._listen: list[zenoh.KeyExpr] = []
        self._match: dict[str, bool] = {}
        self._step_lock = threading.Lock()
        self._last_k = -1
        self._decls: list = []
        self._token = None
        # the world's lockstep step; a request with another dt is refused (nobody may jump an agent)
        self.step_dt: float | None = None
        self.state = "joining"  # joining, stepping, lagging, failed (zuav status shows it)
        self.state_detail = ""
        self.steps = 0
        self.realtime = False  # the step being computed came from a real-time tick (may catch up)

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
        self._decls.append(self.session.declare_subscriber(expr, on_sample))

    def _listens(self, key: str) -> bool:
        hit = self._match.get(key)
        if hit is None:
            k = zenoh.KeyExpr(key)
            hit = self._match[key] = any(e.intersects(k) for e in self._listen)
        return hit

    def wait_for(self, watermarks: dict[str, int], timeout_s: float) -> list[str]:
        """Block until every listened-to key has reached its watermark; return the keys still short."""
        need = {k: s for k, s in watermarks.items() if k not in self._seq and self._listens(k)}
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
        (call after subscribing)."""
        self._decls.append(self.session.declare_queryable(keys.step(self.world, self.kind, self.ident),
                                                          self._on_query))
        self._decls.append(self.session.declare_subscriber(keys.clock_tick(self.world), self._on_tick))
        self._decls.append(self.session.declare_queryable(keys.state(self.world, self.kind, self.ident),
                                                          self._on_state_query))
        # last: whoever sees this agent alive may step it at once
        self._token = self.session.liveliness().declare_token(keys.alive(self.world, self.kind, self.ident))

    @property
    def sim_time(self) -> float:
        """This agent's simulation time (agents with a clock of their own override it)."""
        return 0.0

    def _on_state_query(self, query: zenoh.Query) -> None:
        with query:
            msg = AgentState(agent=self.name, state=self.state, t=self.sim_time, steps=self.steps,
                             detail=self.state_detail, rejected_messages=self.rejections.total)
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
        query.reply(keys.step(self.world, self.kind, self.ident), codec.encode(reply),
                    encoding=zenoh.Encoding(codec.encoding_of(StepReply)))

    def _on_query(self, query: zenoh.Query) -> None:
        with query:
            try:
                payload = query.payload.to_bytes() if query.payload is not None else b""
                req = codec.decode(payload, StepRequest)
            except codec.DecodeError as e:
                self.rejections.reject(str(query.key_expr), f"step request: {e}")
                self._reply(query, StepReply(agent=self.name, k=-1, error=f"malformed step request: {e}"))
                return
            short = self.wait_for(req.watermarks, self.wait_timeout_s)
            if short:
                self._reply(query, StepReply(agent=self.name, k=req.k, error=(
                    f"waited {self.wait_timeout_s:.0f} s for messages on {', '.join(sorted(short)[:3])}")))
                return
            error = ""
            with self._step_lock:
                bad = self._invalid_step(req)
                if bad:
                    self.rejections.reject(str(query.key_expr), bad)
                    error = bad
                elif req.phase == "step" and req.k == self._last_k:
                    pass  # the same request again: already done, answer as before
                elif req.phase == "step" and self._last_k >= 0 and req.k != self._last_k + 1:
                    error = (f"out of step: asked for step {req.k} but the last step here was {self._last_k} "
                             "(is another clock running on this world?)")
                else:
                    self.realtime = False
                    try:
                        self.on_step(req)
                    except Exception as e:
                        error = f"step {req.k} failed: {type(e).__name__}: {e}"
                    if req.phase == "step":
                        self._last_k = req.k
                        self._stepped(error)
                        self._publish_rejection_events(req.t + req.dt)
            self._reply(query, StepReply(agent=self.name, k=req.k, published=dict(self._seq), error=error))

    def _invalid_step(self, req: StepRequest) -> str:
        """Why a step request does not fit this world's step ("" if it does)."""
        if req.phase == "step" and self.step_dt is not None and abs(req.dt - self.step_dt) > 1e-9:
            return f"refused step {req.k}: dt = {req.dt} s, but this world steps by {self.step_dt} s"
        return ""

    def _on_tick(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        try:
            req = codec.decode(sample.payload.to_bytes(), StepRequest)
        except codec.DecodeError as e:
            self.rejections.reject(key, str(e))
            return
        bad = self._invalid_step(req)
        if bad:
            self.rejections.reject(key, bad)
            return
        with self._step_lock:
            if req.phase == "step" and req.k > self._last_k:
                self.realtime = True
                error = ""
                try:
                    self.on_step(req)
                except Exception as e:  # a tick that fails is reported; the next one is stepped
                    error = f"step {req.k} failed: {type(e).__name__}: {e}"
                    self.rejections.reject(key, error)
                self._last_k = req.k
                self._stepped(error)
                self._publish_rejection_events(req.t + req.dt)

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

"""Small bus tools behind the CLI: the embedded router, `zuav echo` and `zuav status`."""

from __future__ import annotations

import json
import sys
import threading

import zenoh

from zuav.bus import codec, keys
from zuav.bus import messages as m
from zuav.bus.session import BusError, make_config


def run_router(listen: list[str] | None, connect: list[str] | None, config_file: str | None,
               stop: threading.Event) -> None:
    conf = make_config("router", connect=connect, listen=listen, config_file=config_file)
    where = ", ".join(listen) if listen else f"the endpoints of {config_file}"
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as e:
        raise BusError(f"cannot start a router listening on {where}: {e}") from None
    print(f"zuav router {session.zid()} listening on {where}"
          + (f", connected to {', '.join(connect)}" if connect else ""), flush=True)
    try:
        stop.wait()
    finally:
        session.close()


def format_sample(key: str, payload: bytes, encoding: str) -> str:
    """One line: the key and the decoded message (validated against the key's type) or a raw summary."""
    try:
        msg = codec.decode_for_key(key, payload, encoding)
    except codec.DecodeError as e:
        return f"{key} INVALID ({e}): {payload[:80]!r}"
    if msg is not None or encoding.startswith("application/json"):
        try:
            return f"{key} {json.dumps(json.loads(payload), separators=(',', ':'))}"
        except ValueError:
            pass
    return f"{key} <{len(payload)} bytes {encoding}> {payload[:32].hex()}"


def echo(session: zenoh.Session, expr: str, count: int | None, stop: threading.Event, out=sys.stdout) -> None:
    n = [0]
    lock = threading.Lock()

    def on_sample(s: zenoh.Sample) -> None:
        if s.kind != zenoh.SampleKind.PUT:
            return
        line = format_sample(str(s.key_expr), s.payload.to_bytes(), str(s.encoding))
        with lock:
            print(line, file=out, flush=True)
            n[0] += 1
            if count is not None and n[0] >= count:
                stop.set()

    sub = session.declare_subscriber(expr, on_sample)
    print(f"zuav echo: subscribed to {expr}", file=sys.stderr, flush=True)  # for scripts: samples from here on
    stop.wait()
    sub.undeclare()


def agent_states(session: zenoh.Session, world: str, timeout_s: float = 2.0) -> dict[str, m.AgentState]:
    """What each agent that answers says of itself (validated; garbage is skipped)."""
    out = {}
    for r in session.get(keys.state_all(world), timeout=timeout_s):
        if r.ok is None:
            continue
        try:
            st = codec.decode(r.ok.payload.to_bytes(), m.AgentState)
        except codec.DecodeError:
            continue
        out[st.agent] = st
    return out


def status_lines(session: zenoh.Session, world: str, timeout_s: float = 2.0) -> list[str]:
    """One line per live agent: its name, its state and its simulation time (``zuav status``)."""
    alive = status(session, world, timeout_s)
    states = agent_states(session, world, timeout_s)
    lines = []
    for a in alive:
        st = states.get(a)
        if st is None:
            lines.append(f"{a}  alive")
        else:
            extra = f"  ({st.detail})" if st.detail else ""
            rej = f"  {st.rejected_messages} rejected" if st.rejected_messages else ""
            lines.append(f"{a}  {st.state}  t={st.t:.2f} s  steps={st.steps}{rej}{extra}")
    return lines


def status(session: zenoh.Session, world: str, timeout_s: float = 2.0) -> list[str]:
    agents = []
    for r in session.liveliness().get(keys.alive_all(world), timeout=timeout_s):
        if r.ok is not None:
            a = keys.agent_of_alive(str(r.ok.key_expr))
            if a:
                agents.append(a)
    return sorted(set(agents), key=lambda a: (a.split("/")[0], int(a.split("/")[1]) if a.split("/")[1].isdigit() else 0, a))

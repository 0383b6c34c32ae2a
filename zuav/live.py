"""The live view: a running world streamed to Foxglove over its WebSocket protocol (the ``foxglove-sdk``
package's server), as ``zuav view`` and ``zuav up`` serve it.

Every key of the world (``zuav/<world>/**``) becomes a channel with its JSON Schema (the schemas a
recording carries), and zuav.recording.foxglove derives the Foxglove messages a recording holds (true and
estimated poses, the true, estimated and reported GNSS fixes, flown and planned paths, emitters with their
reach, Remote ID tracks, events as ``foxglove.Log``): a live world and its recording look the same.
Samples are checked against their key's type first (every input is hostile): one that does not decode is
counted and not shown.

Through the same connection a client may act on the world (Foxglove's client publish): a message on a
vehicle's ``uav/<id>/cmd`` (a ``zuav.Command``) or an attacker's ``attack/<id>/control`` (a
``zuav.AttackControl``) is checked as the bus would check it and put on the bus; anything else a client
advertises is refused. What the view's own Zenoh session may publish is the deployment's to decide (the
roles of ``deploy/``: a view started with the operator's credentials commands, one with an observer's
cannot).
"""

from __future__ import annotations

import json
import sys
import threading
import time

import foxglove
import msgspec
import zenoh

from zuav.bus import codec, keys
from zuav.bus import messages as m
from zuav.recording.foxglove import Derivations, scenario_context

DEFAULT_PORT = 8765  # Foxglove's default for its WebSocket connection
REDRAW_S = 1.0  # [D] an emitter's drawing is sent again this often, for a client that connects later


class LiveView:
    def __init__(self, session: zenoh.Session, world: str, host: str = "127.0.0.1", port: int = DEFAULT_PORT,
                 scenario_text: str | None = None, control: bool = True) -> None:
        self.name = "view/0"
        self.session, self.world = session, world
        self.derive = Derivations(*scenario_context(scenario_text), redraw_s=REDRAW_S)
        self.schemas = codec.all_schemas()
        self.ctx = foxglove.Context()
        self._channels: dict[str, object] = {}
        self._lock = threading.Lock()
        self.shown = 0
        self.refused = 0  # samples that did not decode as their key's type, and client messages refused
        self.forwarded = 0
        self.last_refusal = ""
        self._client_topics: dict[tuple[int, int], str] = {}
        self._pubs: dict[str, zenoh.Publisher] = {}
        caps = [foxglove.Capability.ClientPublish] if control else []
        self.note = ""

        def serve(on: int):
            return foxglove.start_server(name=f"zuav {world}", host=host, port=on, capabilities=caps,
                                         supported_encodings=["json"], server_listener=_Listener(self) if control
                                         else None, context=self.ctx)

        try:
            self.server = serve(port)
        except RuntimeError as e:  # the port is taken (another world's view, say): any free one, and say so
            if "bind" not in str(e).lower() or port == 0:
                raise
            self.server = serve(0)
            self.note = f"port {port} is taken ({e}); serving on {self.server.port} instead"
        self.port = self.server.port
        self.url = f"ws://{host}:{self.port}"
        self._sub = session.declare_subscriber(f"{keys.world(world)}/**", self._on)

    # -- the world, out ---------------------------------------------------------------------------------
    def _channel(self, topic: str, schema_name: str | None):
        ch = self._channels.get(topic)
        if ch is None:
            schema = None
            if schema_name and schema_name in self.schemas:
                schema = foxglove.Schema(name=schema_name, encoding="jsonschema",
                                         data=json.dumps(self.schemas[schema_name]).encode())
            ch = foxglove.Channel(topic, schema=schema, message_encoding="json", context=self.ctx)
            self._channels[topic] = ch
        return ch

    def _on(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        key = str(sample.key_expr)
        if "/foxglove/" in key or not keys.is_concrete(key):
            return  # derived here, never taken from the bus; a wildcard put names no key
        enc = str(sample.encoding)
        if not enc.startswith(codec.JSON_PREFIX):
            return  # raw MAVLink frames and other binary payloads have no JSON channel
        payload = sample.payload.to_bytes()
        try:
            msg = codec.decode_for_key(key, payload, enc)
        except codec.DecodeError as e:
            with self._lock:
                self.refused += 1
                self.last_refusal = f"{key}: {e}"
            return
        att = sample.attachment.to_bytes() if sample.attachment is not None else None
        stamp = codec.unpack_stamp(att)
        t_ns = stamp.t_ns if stamp is not None else time.time_ns()
        with self._lock:
            try:
                self._channel(key, enc[len(codec.JSON_PREFIX):]).log(payload, log_time=t_ns)
                self.shown += 1
                if msg is not None:
                    for topic, obj in self.derive.derive(key, msg, t_ns):
                        self._channel(topic, m.schema_name(type(obj))).log(msgspec.json.encode(obj), log_time=t_ns)
            except Exception as e:  # noqa: BLE001 - one bad sample must not end the view
                self.refused += 1
                self.last_refusal = f"{key}: {type(e).__name__}: {e}"

    # -- a client, in ---------------------------------------------------------------------------------
    def _allowed(self, topic: str):
        """The message type a client may publish on topic, or None."""
        info = keys.parse(topic)
        if info is None or info.world != self.world or not keys.is_concrete(topic):
            return None
        if topic.endswith("/cmd") and "/uav/" in topic:
            return m.Command
        if topic.endswith("/control") and "/attack/" in topic:
            return m.AttackControl
        return None

    def client_message(self, topic: str, data: bytes) -> str | None:
        """Check a client's message and put it on the bus; the reason it was refused, or None."""
        cls = self._allowed(topic)
        if cls is None:
            reason = f"{topic}: clients may publish a zuav.Command on uav/<id>/cmd or a zuav.AttackControl on " \
                     "attack/<id>/control of this world only"
        else:
            try:
                codec.decode(bytes(data), cls)
                reason = None
            except codec.DecodeError as e:
                reason = f"{topic}: {e}"
        with self._lock:
            if reason is not None:
                self.refused += 1
                self.last_refusal = reason
                return reason
            pub = self._pubs.get(topic)
            if pub is None:
                pub = self._pubs[topic] = self.session.declare_publisher(
                    topic, encoding=zenoh.Encoding(codec.encoding_of(cls)))
            pub.put(bytes(data))
            self.forwarded += 1
        return None

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except Exception:  # noqa: BLE001
            pass
        self.server.stop()


class _Listener(foxglove.ServerListener):
    """foxglove.ServerListener: a client's advertised channels and the messages it sends on them."""

    def __init__(self, view: LiveView) -> None:
        self.view = view

    def on_client_advertise(self, client, channel) -> None:
        self.view._client_topics[(client.id, channel.id)] = channel.topic

    def on_client_unadvertise(self, client, client_channel_id) -> None:
        self.view._client_topics.pop((client.id, client_channel_id), None)

    def on_message_data(self, client, client_channel_id, data) -> None:
        topic = self.view._client_topics.get((client.id, client_channel_id))
        if topic is None:
            return
        reason = self.view.client_message(topic, data)
        if reason is not None:
            print(f"zuav view: refused a client's message: {reason}", file=sys.stderr, flush=True)

"""MCAP writing of bus samples: one channel per key, JSON Schema per message type, sim time as log time.

Each channel's metadata keeps what replay needs to put the sample back on the bus unchanged: the Zenoh
key, the encoding and the publisher (the MCAP ``sequence`` keeps the per-key sequence number). For every
``uav/<id>/truth`` sample the writer also derives a ``foxglove.PoseInFrame`` (frame "world", ENU) and a
``foxglove.LocationFix`` and a ``foxglove.SceneUpdate`` (a body, a heading arrow and a label) so the file
opens in Foxglove with the drones in 3D and on the map; every emitter on ``air/*`` becomes a scene entity
(``air/<medium>/<id>/foxglove/scene``) with a sphere of the distance at which it acts.

The file is written in small chunks and flushed to the OS whenever the queue runs dry: after a crash
every complete chunk can be recovered with ``mcap.stream_reader.StreamReader`` (see :func:`recover`).
"""

from __future__ import annotations

import json
import math
import queue
import threading
import tomllib
from pathlib import Path

import msgspec
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from zuav import __version__
from zuav.bus import codec, keys
from zuav.bus import messages as m
from zuav.models.propagation import ATMOSPHERE, Atmosphere, effect_radius_m

_STOP = object()


def _quat(roll: float, pitch: float, yaw: float) -> m.Quaternion:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return m.Quaternion(w=cr * cp * cy + sr * sp * sy, x=sr * cp * cy - cr * sp * sy,
                        y=cr * sp * cy + sr * cp * sy, z=cr * cp * sy - sr * sp * cy)


_BODY = m.Color(r=0.2, g=0.5, b=0.9, a=0.9)
_HEADING = m.Color(r=1.0, g=0.4, b=0.1, a=1.0)
_LABEL = m.Color(r=1.0, g=1.0, b=1.0, a=1.0)
_EMITTER_COLORS = {"noise_jammer": m.Color(r=0.9, g=0.1, b=0.1, a=1.0), "gnss_spoofer": m.Color(r=1.0, g=0.6, b=0.0, a=1.0),
                   "tone": m.Color(r=0.6, g=0.2, b=0.9, a=1.0), "laser": m.Color(r=0.1, g=0.9, b=0.2, a=1.0),
                   "pattern": m.Color(r=0.1, g=0.9, b=0.2, a=1.0)}


def _stamp(t_ns: int) -> m.Time:
    return m.Time(sec=t_ns // 1_000_000_000, nsec=t_ns % 1_000_000_000)


class McapBusWriter:
    def __init__(self, path: str | Path, chunk_size: int = 64 * 1024, scenario_text: str | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "wb")
        self._w = Writer(self._f, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._w.start(profile="", library=f"zuav {__version__}")
        if scenario_text:
            self._w.add_attachment(create_time=0, log_time=0, name="scenario.toml", media_type="application/toml",
                                   data=scenario_text.encode())
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._all_schemas = codec.all_schemas()
        self._last_t_ns = 0
        self._drawn: dict[str, tuple] = {}  # emitter key -> (active, position) last drawn
        self._atmosphere = ATMOSPHERE  # the scenario's, for how far its sound sources reach
        if scenario_text:
            try:
                a = tomllib.loads(scenario_text).get("atmosphere", {})
                self._atmosphere = Atmosphere(float(a.get("temperature_c", 20.0)), float(a.get("humidity_pct", 50.0)),
                                              float(a.get("pressure_kpa", 101.325)), bool(a.get("sound_absorption", True)))
            except (tomllib.TOMLDecodeError, TypeError, ValueError, AttributeError):
                pass  # the scenario was checked where it was loaded; the drawing keeps ISO's reference air
        self.count = 0
        self.by_key: dict[str, int] = {}
        self._q: queue.Queue = queue.Queue()
        self._closed = False
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._thread.start()

    # -- called from subscriber threads ----------------------------------------------------------
    def add(self, key: str, encoding: str, payload: bytes, stamp: codec.Stamp | None, msg=None) -> None:
        if not self._closed:
            self._q.put((key, encoding, payload, stamp, msg))

    # -- writer thread -----------------------------------------------------------------------------
    def _schema(self, name: str) -> int:
        sid = self._schemas.get(name)
        if sid is None:
            schema = self._all_schemas.get(name)
            if schema is None:
                return 0
            sid = self._w.register_schema(name=name, encoding=SchemaEncoding.JSONSchema,
                                          data=json.dumps(schema).encode())
            self._schemas[name] = sid
        return sid

    def _channel(self, topic: str, encoding: str, metadata: dict[str, str]) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            if encoding.startswith(codec.JSON_PREFIX):
                sid = self._schema(encoding[len(codec.JSON_PREFIX):])
                msg_enc = MessageEncoding.JSON
            else:
                sid = 0
                msg_enc = encoding or "application/octet-stream"
            cid = self._w.register_channel(topic=topic, message_encoding=msg_enc, schema_id=sid, metadata=metadata)
            self._channels[topic] = cid
        return cid

    def _write(self, key, encoding, payload, stamp, msg) -> None:
        t_ns = stamp.t_ns if stamp is not None else self._last_t_ns
        self._last_t_ns = max(self._last_t_ns, t_ns)
        meta = {"zenoh_key": key, "zenoh_encoding": encoding, "publisher": stamp.publisher if stamp else ""}
        cid = self._channel(key, encoding, meta)
        self._w.add_message(cid, log_time=t_ns, publish_time=t_ns, data=payload, sequence=stamp.seq if stamp else 0)
        self.count += 1
        self.by_key[key] = self.by_key.get(key, 0) + 1
        if isinstance(msg, m.UavTruth):
            self._foxglove(key, msg, t_ns)
        elif isinstance(msg, (m.RfEmission, m.AcousticEmission, m.OpticalEmission)):
            self._emitter_scene(key, msg, t_ns)

    def _emitter_scene(self, key: str, msg, t_ns: int) -> None:
        """An emitter as a scene entity: a small cube where it is and a translucent sphere of the distance
        at which it acts (zuav.models.propagation.effect_radius_m); deleted while it is off. Drawn when
        it switches or moves, not every step."""
        state = (msg.active, tuple(msg.pos_enu))
        if self._drawn.get(key) == state or (not msg.active and key not in self._drawn):
            return
        self._drawn[key] = state
        from zuav.runtime.world import emission_from_message

        e = emission_from_message(msg)
        info = keys.parse(key)
        ident = f"emitter/{e.emitter}"
        if msg.active:
            p = m.Pose(position=m.Vector3(x=e.pos_enu[0], y=e.pos_enu[1], z=e.pos_enu[2]),
                       orientation=m.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))
            d = 2.0 * effect_radius_m(e, self._atmosphere)
            color = _EMITTER_COLORS.get(e.kind, _LABEL)
            reach = m.Color(r=color.r, g=color.g, b=color.b, a=0.15)
            update = m.SceneUpdate(entities=[m.SceneEntity(
                timestamp=_stamp(t_ns), frame_id="world", id=ident, lifetime=m.Duration(sec=0, nsec=0),
                frame_locked=False, metadata=[m.KeyValuePair(key="kind", value=e.kind),
                                              m.KeyValuePair(key="effect_radius_m", value=f"{d / 2:.1f}")],
                arrows=[], cubes=[m.CubePrimitive(pose=p, size=m.Vector3(x=0.4, y=0.4, z=0.4), color=color)],
                spheres=[m.SpherePrimitive(pose=p, size=m.Vector3(x=d, y=d, z=d), color=reach)] if d > 0 else [],
                texts=[m.TextPrimitive(pose=p, billboard=True, font_size=14.0, scale_invariant=True, color=color,
                                       text=f"{e.emitter} ({e.kind})")])])
        else:
            update = m.SceneUpdate(deletions=[m.SceneEntityDeletion(timestamp=_stamp(t_ns), type=0, id=ident)],
                                   entities=[])
        enc = codec.encoding_of(m.SceneUpdate)
        cid = self._channel(keys.emitter_scene(info.world, e.medium, e.emitter), enc, {"derived_from": key})
        self._w.add_message(cid, log_time=t_ns, publish_time=t_ns, data=msgspec.json.encode(update))

    def _foxglove(self, key: str, truth: m.UavTruth, t_ns: int) -> None:
        info = keys.parse(key)
        pose = m.PoseInFrame(timestamp=_stamp(t_ns), frame_id="world", pose=m.Pose(
            position=m.Vector3(x=truth.pos_enu[0], y=truth.pos_enu[1], z=truth.pos_enu[2]),
            orientation=_quat(*truth.roll_pitch_yaw)))
        fix = m.LocationFix(timestamp=_stamp(t_ns), frame_id="world", latitude=truth.lat_deg,
                            longitude=truth.lon_deg, altitude=truth.alt_m, position_covariance=[0.0] * 9,
                            position_covariance_type=0)
        scene = m.SceneUpdate(entities=[m.SceneEntity(
            timestamp=_stamp(t_ns), frame_id="world", id=f"uav/{truth.id}", lifetime=m.Duration(sec=0, nsec=0),
            frame_locked=False, metadata=[m.KeyValuePair(key="landed", value=str(truth.landed).lower())],
            cubes=[m.CubePrimitive(pose=pose.pose, size=m.Vector3(x=0.5, y=0.5, z=0.12), color=_BODY)],
            arrows=[m.ArrowPrimitive(pose=pose.pose, shaft_length=0.5, shaft_diameter=0.05, head_length=0.2,
                                     head_diameter=0.12, color=_HEADING)],
            texts=[m.TextPrimitive(pose=m.Pose(position=m.Vector3(x=truth.pos_enu[0], y=truth.pos_enu[1],
                                                                  z=truth.pos_enu[2] + 0.6),
                                               orientation=m.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
                                   billboard=True, font_size=14.0, scale_invariant=True, color=_LABEL,
                                   text=f"uav/{truth.id}")])])
        for leaf, obj in (("pose", pose), ("location", fix), ("scene", scene)):
            enc = codec.encoding_of(type(obj))
            cid = self._channel(keys.foxglove(info.world, truth.id, leaf), enc, {"derived_from": key})
            self._w.add_message(cid, log_time=t_ns, publish_time=t_ns, data=msgspec.json.encode(obj))

    def _run(self) -> None:
        while True:
            item = self._q.get()
            if item is _STOP:
                return
            if self._q.empty():
                self._f.flush()
            try:
                self._write(*item)
            except Exception as e:  # keep recording whatever else arrives
                print(f"zuav recorder: could not write a message on {item[0]}: {e}", flush=True)

    def close(self) -> None:
        """Write everything queued, the summary and the footer. Safe to call twice."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._q.put(_STOP)
        self._thread.join()
        self._w.finish()
        self._f.close()


def recover(path: str | Path) -> list[McapMessage]:
    """Every message of the complete chunks of a possibly unfinished MCAP file (a killed recorder)."""
    out = []
    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f, skip_magic=False, emit_chunks=False).records:
                if isinstance(rec, McapMessage):
                    out.append(rec)
        except Exception:
            pass  # the truncated tail
    return out

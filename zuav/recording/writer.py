"""MCAP writing of bus samples: one channel per key, JSON Schema per message type, sim time as log time.

Each channel's metadata keeps what replay needs to put the sample back on the bus unchanged: the Zenoh
key, the encoding and the publisher (the MCAP ``sequence`` keeps the per-key sequence number). The writer
also writes the Foxglove messages zuav.recording.foxglove derives from the samples (true and estimated
poses, the true, estimated and reported GNSS fixes, flown and planned paths, emitters with their reach,
Remote ID tracks, events as ``foxglove.Log``), the same the live view (zuav.live) streams, so the file
opens in Foxglove with the drones in 3D and on the map.

The file is written in small chunks and flushed to the OS whenever the queue runs dry: after a crash
every complete chunk can be recovered with ``mcap.stream_reader.StreamReader`` (see :func:`recover`).
"""

from __future__ import annotations

import json
import queue
import threading
from pathlib import Path

import msgspec
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from zuav import __version__
from zuav.bus import codec
from zuav.recording.foxglove import Derivations, scenario_context

_STOP = object()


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
        # the Foxglove messages derived from the samples (zuav.recording.foxglove), with the scenario's air
        # (how far its sound sources reach) and origin (an estimate's WGS84 fix)
        self._derive = Derivations(*scenario_context(scenario_text))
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
        if msg is not None:
            for topic, obj in self._derive.derive(key, msg, t_ns):
                dcid = self._channel(topic, codec.encoding_of(type(obj)), {"derived_from": key})
                self._w.add_message(dcid, log_time=t_ns, publish_time=t_ns, data=msgspec.json.encode(obj))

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

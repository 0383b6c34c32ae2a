"""Encoding and validated decoding of bus payloads, JSON Schemas, and the rejection bookkeeping.

Payloads are JSON (msgspec); the schema name travels in the Zenoh encoding as
``application/json;<schema>``. Every sample also carries an attachment with its publisher, a
per-(publisher, key) sequence number and its simulation time, which lockstep and the recorder use.
"""

from __future__ import annotations

import functools
import struct
import sys
import threading
from dataclasses import dataclass

import msgspec

from zuav.bus import messages as m

_ENCODERS = msgspec.json.Encoder()
_DECODERS: dict[type, msgspec.json.Decoder] = {}
JSON_PREFIX = "application/json;"


class DecodeError(ValueError):
    """A payload that does not match its key's message type."""


def encode(msg: msgspec.Struct) -> bytes:
    return _ENCODERS.encode(msg)


@functools.cache
def encoding_of(cls: type) -> str:
    return JSON_PREFIX + m.schema_name(cls)


def decode(payload: bytes, cls: type):
    dec = _DECODERS.get(cls)
    if dec is None:
        dec = _DECODERS[cls] = msgspec.json.Decoder(cls)
    try:
        return dec.decode(payload)
    except (msgspec.ValidationError, msgspec.DecodeError) as e:
        raise DecodeError(str(e)) from None


def expected_type(key: str) -> type | None:
    """The message type a key carries (zuav.bus.contract), or None for raw keys (MAVLink, Remote ID)
    and unknown ones."""
    from zuav.bus.contract import type_for

    return type_for(key)


def decode_for_key(key: str, payload: bytes, encoding: str):
    """Validate a sample against its key's type (and the schema named in its encoding)."""
    cls = expected_type(key)
    if cls is None:
        return None
    want = encoding_of(cls)
    if encoding != want:
        raise DecodeError(f"encoding {encoding!r} where {want!r} was expected")
    return decode(payload, cls)


# -- attachment: publisher, sequence number, sim time ----------------------------------------------
_ATT = struct.Struct("<qq")


@dataclass(frozen=True)
class Stamp:
    seq: int
    t_ns: int
    publisher: str


def pack_stamp(seq: int, t: float, publisher: str) -> bytes:
    return _ATT.pack(seq, int(round(t * 1e9))) + publisher.encode()


def unpack_stamp(att: bytes | None) -> Stamp | None:
    if att is None or len(att) < _ATT.size:
        return None
    seq, t_ns = _ATT.unpack_from(att)
    try:
        return Stamp(seq, t_ns, att[_ATT.size:].decode())
    except UnicodeDecodeError:
        return None


# -- rejected input ------------------------------------------------------------------------------
class Rejections:
    """Counts malformed input per key and says so once per key (then only counts)."""

    def __init__(self, agent: str, stream=None, on_first=None) -> None:
        self.agent = agent
        self.stream = stream or sys.stderr
        self.counts: dict[str, int] = {}
        self._lock = threading.Lock()
        self.on_first = on_first  # (key, reason) -> None, called once per key (the agent makes it an event)

    def reject(self, key: str, reason: str) -> None:
        with self._lock:
            n = self.counts.get(key, 0) + 1
            self.counts[key] = n
        if n == 1 and self.on_first is not None:
            self.on_first(key, reason)
        if n == 1:
            print(f"zuav {self.agent}: dropped a malformed message on {key}: {reason} "
                  "(further ones on this key are only counted)", file=self.stream, flush=True)

    @property
    def total(self) -> int:
        return sum(self.counts.values())


# -- JSON Schemas ----------------------------------------------------------------------------------
def _inline(node, defs):
    if isinstance(node, dict):
        if "$ref" in node and len(node) == 1:
            name = node["$ref"].split("/")[-1]
            return _inline(defs[name], defs)
        return {k: _inline(v, defs) for k, v in node.items()}
    if isinstance(node, list):
        return [_inline(v, defs) for v in node]
    return node


def json_schema(cls: type) -> dict:
    """Self-contained JSON Schema ("type": "object", no $ref) as Foxglove and MCAP readers expect."""
    raw = msgspec.json.schema(cls)
    defs = raw.get("$defs", {})
    root = _inline({k: v for k, v in raw.items() if k != "$defs"}, defs)
    out = {"$schema": "https://json-schema.org/draft/2020-12/schema"}
    out.update(root)
    out["title"] = m.schema_name(cls)
    return out


def all_schemas() -> dict[str, dict]:
    return {m.schema_name(t): json_schema(t) for t in (*m.BUS_TYPES, *m.FOXGLOVE_TYPES.values())}

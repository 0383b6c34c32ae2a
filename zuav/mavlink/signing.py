"""MAVLink 2 message signing on one link (mavlink-devguide message_signing.md, as in the reference §A.12).

A signed frame has incompat flag 0x01 and a 13-byte trailer: link id, a 48-bit timestamp (10 µs units
since 2015-01-01 UTC) and the first 6 bytes of SHA-256(key ‖ header ‖ payload ‖ CRC ‖ link id ‖
timestamp). A receiver rejects a bad signature, a timestamp not above the last one of its (sysid,
compid, link id) stream, and a new stream more than a minute behind its own time.

Modes, per link (the attack notes' ``off | on-accept-unsigned | on-strict | misconfigured-no-key``):

- ``off``: nothing is checked, nothing signed.
- ``accept-unsigned``: outgoing frames are signed; incoming signed frames must verify, unsigned ones pass.
- ``strict``: only frames that verify pass (RADIO_STATUS excepted, as MAVProxy and QGC allow).
- ``misconfigured``: signing is "on" but no key is loaded, so everything passes: PX4 issue #26813
  (MAV_SIGN_CFG set without a key accepts all messages).

The key is 32 bytes, from a file (hex or raw) or SETUP_SIGNING, which is accepted only while disarmed
(ArduPilot and PX4 refuse it armed).
"""

from __future__ import annotations

import hashlib
import struct
from dataclasses import dataclass, field
from pathlib import Path

from zuav.mavlink.wire import mavlink

MODES = ("off", "accept-unsigned", "strict", "misconfigured")
EPOCH_2015_UNIX = 1420070400  # s, the signing timestamp's origin
NEW_STREAM_SLACK = 6_000_000  # 10 µs units: one minute (devguide)
# the simulated world's calendar: sim time 0 is 2026-01-01 00:00:00 UTC [D], so signing timestamps are
# deterministic in lockstep
SIM_EPOCH_UNIX = 1767225600
ALWAYS_ALLOWED = {mavlink.MAVLINK_MSG_ID_RADIO_STATUS}


def load_key(path: str | Path) -> bytes:
    """A 32-byte key from a file: 64 hex digits, or 32 raw bytes."""
    data = Path(path).read_bytes()
    text = data.strip()
    try:
        key = bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        key = data
    if len(key) != 32:
        raise ValueError(f"{path}: a MAVLink signing key is 32 bytes (64 hex digits), not {len(key)}")
    return key


def sim_timestamp(t: float) -> int:
    """The signing timestamp at simulated time t."""
    return int(round((SIM_EPOCH_UNIX - EPOCH_2015_UNIX + t) * 100_000))


@dataclass
class Signing:
    mode: str = "off"
    key: bytes | None = None
    timestamp: int = 0  # our clock, 10 µs units; never goes back
    streams: dict = field(default_factory=dict)  # (link id, sysid, compid) -> last accepted timestamp
    accepted_signed: int = 0
    accepted_unsigned: int = 0
    rejected: int = 0
    last_reason: str = ""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"signing mode {self.mode!r}; expected one of {', '.join(MODES)}")
        if self.mode in ("accept-unsigned", "strict") and self.key is None:
            raise ValueError(f"signing mode {self.mode!r} needs a 32-byte key")
        if self.mode == "misconfigured":
            self.key = None

    @property
    def signs_outgoing(self) -> bool:
        return self.mode in ("accept-unsigned", "strict") and self.key is not None

    def advance(self, t: float) -> None:
        self.timestamp = max(self.timestamp, sim_timestamp(t))

    def configure_encoder(self, enc: "mavlink.MAVLink") -> None:
        """Sign what ``enc`` sends (pymavlink signs outgoing frames itself; its incoming checks are not used)."""
        enc.signing.secret_key = self.key if self.signs_outgoing else None
        enc.signing.sign_outgoing = self.signs_outgoing
        enc.signing.timestamp = max(enc.signing.timestamp, self.timestamp)

    def check(self, msg) -> bool:
        """Whether a received message passes this link's policy (counted either way)."""
        if self.mode in ("off", "misconfigured"):
            self.accepted_unsigned += 1
            return True
        buf = bytes(msg.get_msgbuf())
        signed = len(buf) > 13 and buf[0] == mavlink.PROTOCOL_MARKER_V2 and buf[2] & mavlink.MAVLINK_IFLAG_SIGNED
        if not signed:
            if self.mode == "accept-unsigned" or msg.get_msgId() in ALWAYS_ALLOWED:
                self.accepted_unsigned += 1
                return True
            return self._reject("unsigned")
        link_id = buf[-13]
        lo, hi = struct.unpack("<IH", buf[-12:-6])
        ts = lo | (hi << 32)
        if hashlib.sha256(self.key + buf[:-6]).digest()[:6] != buf[-6:]:
            return self._reject("bad signature")
        stream = (link_id, msg.get_srcSystem(), msg.get_srcComponent())
        last = self.streams.get(stream)
        if last is not None and ts <= last:
            return self._reject("old timestamp (replayed?)")
        if last is None and ts + NEW_STREAM_SLACK < self.timestamp:
            return self._reject("new stream more than a minute behind")
        self.streams[stream] = ts
        self.timestamp = max(self.timestamp, ts)
        self.accepted_signed += 1
        return True

    def _reject(self, why: str) -> bool:
        self.rejected += 1
        self.last_reason = why
        return False

    def setup(self, key: bytes, initial_timestamp: int) -> None:
        """SETUP_SIGNING: a new key (the caller has checked the vehicle is disarmed). A vehicle whose
        signing is off starts accepting unsigned frames and signing its own."""
        self.key = bytes(key)
        self.timestamp = max(self.timestamp, int(initial_timestamp))
        self.streams.clear()
        if self.mode in ("off", "misconfigured"):
            self.mode = "accept-unsigned"

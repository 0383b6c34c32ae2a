"""MAVLink 2 framing for one component: encode messages with its sequence numbers (signed when the link
signs), parse datagrams into messages. A broken frame (bad CRC, truncated, unknown id, random bytes) is
counted and dropped; it never raises and never leaves parser state behind for the next datagram."""

from __future__ import annotations

import threading

import os

os.environ.setdefault("MAVLINK20", "1")  # pymavlink's mavutil reads it at import; zuav sends MAVLink 2 and,
# as PX4 does, also reads MAVLink 1 from a ground station that speaks it (strict signing refuses it: v1 has no signature)

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402


class _Sink:
    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def write(self, data) -> None:
        self.frames.append(bytes(data))


class Wire:
    def __init__(self, sysid: int, compid: int = 1) -> None:
        self._sink = _Sink()
        self.enc = mavlink.MAVLink(self._sink, srcSystem=sysid, srcComponent=compid)
        self.dec = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.dec.robust_parsing = True
        self.bad_frames = 0
        self.good_frames = 0
        self.last_error = ""

    @property
    def sysid(self) -> int:
        return self.enc.srcSystem

    def encode(self, msg) -> bytes:
        self.enc.send(msg)
        return self._sink.frames.pop()

    def _reset_parser(self) -> None:
        d = self.dec
        d.buf = bytearray()
        d.buf_index = 0
        d.expected_length = mavlink.HEADER_LEN_V1 + 2
        d.have_prefix_error = False

    def parse(self, data: bytes) -> list:
        """The messages in one datagram (signature bytes kept: ``msg.get_msgbuf()``)."""
        self._reset_parser()
        out = []
        try:
            msgs = self.dec.parse_buffer(bytes(data)) or []
        except Exception as e:  # noqa: BLE001 - pymavlink raises on some malformed payloads
            self.bad_frames += 1
            self.last_error = f"{type(e).__name__}: {e}"
            self._reset_parser()
            return out
        for msg in msgs:
            if msg.get_type() in ("BAD_DATA", "UNKNOWN") or msg.get_msgId() < 0:
                self.bad_frames += 1
                self.last_error = getattr(msg, "reason", msg.get_type())
                continue
            self.good_frames += 1
            out.append(msg)
        if self.dec.buf_len() > 0:  # a truncated frame at the end: dropped with its datagram
            self.bad_frames += 1
            self.last_error = "truncated frame"
        self._reset_parser()
        return out


class StreamFramer:
    """Cuts a byte stream (a TCP connection) into whole MAVLink frames. A stream has no datagram
    boundaries: a frame may arrive split over several reads, or byte by byte as QGroundControl's TCP link
    can send it. Bytes before a start marker are skipped (counted); a partial frame waits for the rest."""

    MAX_BUFFER = 65536  # [D] bytes held for one connection; past that the oldest are skipped

    def __init__(self, check=None) -> None:
        self.buf = bytearray()
        self.skipped = 0
        # check(frame) -> bool: is this a whole, valid frame (CRC)? A start marker inside junk or a truncated
        # frame makes a candidate that fails; the framer then looks for the next marker one byte on, so the
        # frame that follows a broken one is not lost with it
        self.check = check

    @staticmethod
    def _length(buf) -> int | None:
        """The whole frame's length at buf[0], or None while its header is incomplete."""
        if buf[0] == 0xFE:  # MAVLink 1: STX, len, seq, sys, comp, msgid, payload, crc(2)
            return buf[1] + 8 if len(buf) >= 2 else None
        if len(buf) < 3:
            return None
        # MAVLink 2: STX, len, incompat, compat, seq, sys, comp, msgid(3), payload, crc(2), signature(13)
        return buf[1] + 12 + (13 if buf[2] & 0x01 else 0)

    def feed(self, data: bytes) -> list[bytes]:
        self.buf += data
        if len(self.buf) > self.MAX_BUFFER:
            cut = len(self.buf) - self.MAX_BUFFER
            del self.buf[:cut]
            self.skipped += cut
        out = []
        while self.buf:
            if self.buf[0] not in (0xFD, 0xFE):
                nxt = min((i for i in (self.buf.find(b"\xfd"), self.buf.find(b"\xfe")) if i >= 0), default=len(self.buf))
                self.skipped += nxt
                del self.buf[:nxt]
                continue
            n = self._length(self.buf)
            if n is None or len(self.buf) < n:
                # a candidate waiting for its rest: a start marker in junk claims up to 280 bytes, and would
                # hold a whole valid frame that follows it until that many more bytes came. A complete frame
                # whose CRC checks further on shows the candidate was junk (PX4's parser only resyncs once
                # the claimed length has arrived; this answers a command sent after noise at once)
                later = self._next_valid(1)
                if later is None:
                    break
                self.skipped += later
                del self.buf[:later]
                continue
            frame = bytes(self.buf[:n])
            if self.check is not None and not self.check(frame):
                del self.buf[:1]
                self.skipped += 1
                continue
            out.append(frame)
            del self.buf[:n]
        return out

    def _next_valid(self, start: int) -> int | None:
        """The offset of the first whole frame at or after start that passes the check, None if none."""
        if self.check is None:
            return None
        buf = self.buf
        i = start
        while True:
            hits = [j for j in (buf.find(b"\xfd", i), buf.find(b"\xfe", i)) if j >= 0]
            if not hits:
                return None
            i = min(hits)
            n = self._length(buf[i:])
            if n is not None and len(buf) - i >= n and self.check(bytes(buf[i:i + n])):
                return i
            i += 1


_checker: "Wire | None" = None
_checker_lock = threading.Lock()


def frame_is_valid(frame: bytes) -> bool:
    """One whole MAVLink frame whose CRC checks (common dialect), for StreamFramer."""
    global _checker
    with _checker_lock:
        if _checker is None:
            _checker = Wire(0, 0)
        before = _checker.bad_frames
        return len(_checker.parse(frame)) == 1 and _checker.bad_frames == before

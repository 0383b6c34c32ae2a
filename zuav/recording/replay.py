"""Replay an MCAP recording onto the bus with its original (simulation-time) rhythm, scaled by speed.

Each message goes back on its original key (or the same key in another world) with its original
payload, encoding and stamp (publisher, sequence number, sim time), so a live subscriber sees what it
saw during the run. Derived Foxglove channels are not replayed. A finished file streams through its
index; an unfinished one (a killed recorder) replays what its complete chunks hold.
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path
from typing import Iterator

import zenoh
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader

from zuav.bus import codec, keys


class ReplayError(RuntimeError):
    pass


# the world's control plane: replaying these would step, stall or confuse a live world's agents
CONTROL_SECTIONS = ("clock", "step", "alive", "state")
MAX_GAP_S = 10.0  # [D] a longer silence in a recording (a damaged or forged log time) is shortened to this


def replay_key_problem(key: str) -> str:
    """Why a recorded channel's key may not be put back on the bus ("" if it may)."""
    info = keys.parse(key)
    if info is None:
        return "not a zuav key"
    if not keys.is_concrete(key):
        return "a key expression with wildcards"
    if any(not keys.valid_chunk(c) for c in key.split("/")):
        return "an empty or malformed chunk"
    if info.section in CONTROL_SECTIONS:
        return f"the world's control plane ({info.section}/...), never replayed"
    return ""


def iter_recording(path: str | Path) -> Iterator[tuple[Channel, Message]]:
    """(channel, message) pairs in log-time order. A finished file streams through its index; an
    unfinished one (a killed recorder) is recovered chunk by chunk, then sorted in memory."""
    path = Path(path)
    if not path.is_file():
        raise ReplayError(f"{path}: no such recording")
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            if reader.get_summary() is None:
                raise McapError("no summary")
    except Exception:
        yield from _recovered(path)
        return
    with open(path, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
            yield channel, message


def _recovered(path: Path) -> list[tuple[Channel, Message]]:
    out: list[tuple[Channel, Message]] = []
    channels: dict[int, Channel] = {}
    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f, skip_magic=False, emit_chunks=False).records:
                if isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Message) and rec.channel_id in channels:
                    out.append((channels[rec.channel_id], rec))
        except Exception:
            pass  # the truncated tail
    if not out:
        raise ReplayError(f"{path}: not an MCAP recording, or nothing in it can be recovered")
    out.sort(key=lambda cm: cm[1].log_time)
    return out


def load(path: str | Path) -> list[tuple[Channel, Message]]:
    """All (channel, message) pairs of a recording in log-time order."""
    return list(iter_recording(path))


def replay(session: zenoh.Session, path: str | Path, speed: float = 1.0, world: str | None = None,
           stop: threading.Event | None = None) -> int:
    """Publish a recording; returns how many messages were put on the bus."""
    if not speed > 0 or speed == float("inf"):
        raise ReplayError("--speed must be a positive number")
    if world is not None and not keys.valid_chunk(world):
        raise ReplayError(f"--world {world!r}: a world name uses only letters, digits, '_' and '-'")
    stop = stop or threading.Event()
    pubs: dict[tuple[str, str], zenoh.Publisher] = {}
    t0_log = None
    t0 = time.monotonic()
    sent = 0
    refused: dict[str, str] = {}
    last_log = None
    for channel, msg in iter_recording(path):
        if "zenoh_key" not in channel.metadata:
            continue  # derived Foxglove channels
        if stop.is_set():
            break
        key = channel.metadata["zenoh_key"]
        if world:
            key = keys.with_world(key, world)
        problem = replay_key_problem(key)
        if problem:
            if key not in refused:
                refused[key] = problem
                print(f"zuav replay: not replaying channel {key!r}: {problem}", file=sys.stderr, flush=True)
            continue
        if t0_log is None:
            t0_log, t0 = msg.log_time, time.monotonic()
        elif msg.log_time - last_log > MAX_GAP_S * 1e9:  # a silence longer than any run's: shortened
            print(f"zuav replay: a gap of {(msg.log_time - last_log) / 1e9:.3g} s in the recording is "
                  f"shortened to {MAX_GAP_S:.0f} s", file=sys.stderr, flush=True)
            t0_log += msg.log_time - last_log - int(MAX_GAP_S * 1e9)
        last_log = msg.log_time
        enc = channel.metadata.get("zenoh_encoding", "")
        pub = pubs.get((key, enc))
        if pub is None:
            pub = pubs[(key, enc)] = session.declare_publisher(
                key, encoding=zenoh.Encoding(enc) if enc else None, congestion_control=zenoh.CongestionControl.BLOCK)
        delay = t0 + (msg.log_time - t0_log) / 1e9 / speed - time.monotonic()
        if delay > 0 and stop.wait(delay):
            break  # told to stop while waiting: nothing more goes out
        publisher = channel.metadata.get("publisher", "")
        att = codec.pack_stamp(msg.sequence, msg.log_time / 1e9, publisher) if publisher else None
        pub.put(msg.data, attachment=att)
        sent += 1
    for p in pubs.values():
        p.undeclare()
    return sent

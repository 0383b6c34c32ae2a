"""Turn an unfinished MCAP file (a recorder killed mid-write) into a standard one.

A killed writer leaves no summary or footer, so ``mcap``'s own ``make_reader`` fails on the file
(``RecordLengthLimitExceeded`` or ``EndOfFile``). This reads it linearly up to the last complete
record, skips a chunk whose data is damaged, and writes every schema, channel, message, attachment and
metadata record it found into a new file with index and summary (../shared/reference/zenoh-acl-faults.md §4).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer


class RepairError(ValueError):
    """The input is not an MCAP file at all."""


@dataclass
class RepairReport:
    messages: int = 0
    channels: int = 0
    schemas: int = 0
    attachments: int = 0
    skipped_chunks: int = 0
    complete: bool = False  # the input already ended properly (DataEnd/Footer reached)


def _records(f, report: RepairReport):
    try:
        for rec in StreamReader(f, skip_magic=False, emit_chunks=True).records:
            if isinstance(rec, (DataEnd, Footer)):
                report.complete = True
                return
            if isinstance(rec, Chunk):
                try:
                    inner = breakup_chunk(rec, validate_crc=True)
                except Exception:  # noqa: BLE001 - a damaged chunk is skipped, not fatal
                    report.skipped_chunks += 1
                    continue
                yield from inner
            else:
                yield rec
    except (McapError, struct.error, EOFError):
        return  # the truncated tail


def repair(src: str | Path, dst: str | Path) -> RepairReport:
    """Copy what is readable of ``src`` into a standard, indexed MCAP file ``dst``."""
    src, dst = Path(src), Path(dst)
    with open(src, "rb") as f:
        magic = f.read(8)
        if magic != b"\x89MCAP0\r\n":
            raise RepairError(f"{src}: not an MCAP file (it does not start with the MCAP magic)")
        f.seek(0)
        report = RepairReport()
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        with open(dst, "wb") as out:
            w = Writer(out, chunk_size=1024 * 1024, compression=CompressionType.ZSTD)
            started = False
            for rec in _records(f, report):
                if isinstance(rec, Header):
                    w.start(profile=rec.profile, library=rec.library)
                    started = True
                    continue
                if not started:
                    w.start()
                    started = True
                if isinstance(rec, Schema) and rec.id not in schemas:
                    schemas[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
                    report.schemas += 1
                elif isinstance(rec, Channel) and rec.id not in channels:
                    channels[rec.id] = w.register_channel(rec.topic, rec.message_encoding,
                                                          schemas.get(rec.schema_id, 0), rec.metadata)
                    report.channels += 1
                elif isinstance(rec, Message) and rec.channel_id in channels:
                    w.add_message(channels[rec.channel_id], rec.log_time, rec.data, rec.publish_time, rec.sequence)
                    report.messages += 1
                elif isinstance(rec, Attachment):
                    w.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data)
                    report.attachments += 1
                elif isinstance(rec, Metadata):
                    w.add_metadata(rec.name, rec.metadata)
            if not started:
                w.start()
            w.finish()
    return report


def readable(path: str | Path) -> bool:
    """Does ``mcap``'s own reader open the file and find its summary?"""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as f:
            return make_reader(f).get_summary() is not None
    except Exception:  # noqa: BLE001 - any failure means "not readable as a finished file"
        return False

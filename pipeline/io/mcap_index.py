"""Opening an MCAP drive and its index: the file's own summary, or one rebuilt from a linear scan.

- A finished file (footer, summary with statistics and chunk indexes): through mcap's ``SeekingReader``; a topic
  read decompresses only the chunks that hold that topic, and, once :meth:`DriveReader.stamps` has listed a
  topic, only the chunks of the log-time span of the requested ordinals (``starting_at``/``ending_at``: mcap 1.6).
- A file without its footer (truncated, or a recording that was killed): ``SeekingReader`` cannot use it (it reads the
  footer at the end first), so one linear pass at open walks the records from the start, keeps every complete chunk and
  rebuilds the schemas, channels, chunk indexes and message counts from them, and stops at the cut. Reads then go
  through the same ``SeekingReader`` over the rebuilt index (its ``get_summary`` overridden). ``inventory.truncated``
  and a warning say what was cut and what was read. A finished file without a summary, statistics or chunk indexes is
  indexed the same way, silently. A truncated file without chunks cannot be read (:class:`DriveError`).

The index (:class:`DriveIndex`) holds the schemas, channels, chunk indexes and per-channel message counts, the
profile, the log-time span, and what was cut; :class:`IndexedReader` reads messages over it.
"""

from __future__ import annotations

import struct
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import BinaryIO

import zstandard
from mcap.exceptions import EndOfFile, McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Message, Schema
from mcap.stream_reader import MAGIC_SIZE, StreamReader, breakup_chunk
from mcap.summary import Summary

from pipeline.errors import InputError

_MAGIC = b"\x89MCAP0\r\n"
# What parsing bad or missing bytes raises in mcap (short reads, bad records, bad compressed data).
UNREADABLE = (McapError, struct.error, ValueError, RuntimeError, zstandard.ZstdError)
_SHORT_READ = (EndOfFile, struct.error)
_CHUNK_FIXED_BYTES = 8 + 8 + 8 + 4 + 4 + 8  # start/end time, sizes, crc, string and data length prefixes


class DriveError(InputError):
    """A drive file that cannot be read as asked (the message starts with the file path)."""


class IndexedReader(SeekingReader):
    """mcap's SeekingReader over a summary read from the file or rebuilt by a linear scan."""

    def __init__(self, stream: BinaryIO, summary: Summary):
        stream.seek(0)
        super().__init__(stream)
        self._index_summary = summary

    def get_summary(self) -> Summary:
        return self._index_summary


@dataclass
class DriveIndex:
    summary: Summary  # schemas, channels and chunk indexes
    profile: str
    channel_counts: dict[int, int]
    start_ns: int | None
    end_ns: int | None
    truncated: str | None = None
    warnings: list[str] = field(default_factory=list)


def describe_error(exc: BaseException) -> str:
    text = str(exc)
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def open_mcap(path: str) -> BinaryIO:
    try:
        stream = open(path, "rb")
    except FileNotFoundError:
        raise DriveError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise DriveError(f"{path}: is a directory, expected an MCAP file") from None
    except OSError as exc:
        raise DriveError(f"{path}: cannot open ({exc.strerror or exc})") from None
    magic = stream.read(MAGIC_SIZE)
    if magic != _MAGIC:
        stream.close()
        if not magic:
            why = "empty file"
        elif len(magic) < MAGIC_SIZE:
            why = f"only {len(magic)} bytes"
        else:
            why = f"starts with bytes {magic.hex(' ')}, expected the MCAP magic {_MAGIC.hex(' ')}"
        raise DriveError(f"{path}: not an MCAP file ({why})")
    return stream


def _has_footer(stream: BinaryIO, size: int) -> bool:
    """True when the file ends in the MCAP magic (a finished file); reading a footer of a cut file would parse
    arbitrary bytes."""
    if size < 2 * MAGIC_SIZE:
        return False
    stream.seek(size - MAGIC_SIZE)
    return stream.read(MAGIC_SIZE) == _MAGIC


def _is_indexed(summary: Summary | None) -> bool:
    return (
        summary is not None
        and summary.statistics is not None
        and (bool(summary.chunk_indexes) or summary.statistics.chunk_count == 0)
    )


def read_index(stream: BinaryIO, path: str, size: int) -> DriveIndex:
    """The index of a drive: its own summary when it is finished and complete, else a linear scan."""
    problem = None
    if _has_footer(stream, size):
        try:
            stream.seek(0)
            reader = SeekingReader(stream)
            summary, header = reader.get_summary(), reader.get_header()
        except UNREADABLE as exc:
            problem = f"{path}: summary section unreadable ({describe_error(exc)}); indexed by a linear scan"
        else:
            if _is_indexed(summary):
                stats = summary.statistics
                has_messages = stats.message_count > 0
                return DriveIndex(
                    summary,
                    header.profile,
                    dict(stats.channel_message_counts),
                    stats.message_start_time if has_messages else None,
                    stats.message_end_time if has_messages else None,
                )
    index = _scan(stream, path, size)
    if problem and index.truncated is None:  # else the scan's warning says it
        index.warnings.insert(0, problem)
    return index


def _chunk_index(chunk: Chunk, end_offset: int, channel_ids: Iterable[int]) -> ChunkIndex:
    """The ChunkIndex of a complete chunk record that ends at ``end_offset`` (for SeekingReader's topic filter
    only the channel ids of ``message_index_offsets`` matter)."""
    length = 1 + 8 + _CHUNK_FIXED_BYTES + len(chunk.compression.encode()) + len(chunk.data)
    return ChunkIndex(
        message_start_time=chunk.message_start_time,
        message_end_time=chunk.message_end_time,
        chunk_start_offset=end_offset - length,
        chunk_length=length,
        message_index_offsets={channel_id: 0 for channel_id in channel_ids},
        message_index_length=0,
        compression=chunk.compression,
        compressed_size=len(chunk.data),
        uncompressed_size=chunk.uncompressed_size,
    )


def _add_chunk(summary: Summary, counts: Counter, chunk: Chunk, end_offset: int) -> bool:
    """Add a complete chunk's schemas, channels, message counts and chunk index; False if it holds no message."""
    channels = set()
    for item in breakup_chunk(chunk):
        if isinstance(item, Message):
            counts[item.channel_id] += 1
            channels.add(item.channel_id)
        elif isinstance(item, Schema):
            summary.schemas[item.id] = item
        elif isinstance(item, Channel):
            summary.channels[item.id] = item
    if channels:
        summary.chunk_indexes.append(_chunk_index(chunk, end_offset, channels))
    return bool(channels)


def _cut_description(
    stream: BinaryIO, size: int, offset: int, exc: BaseException, n_messages: int, n_chunks: int, data_end: bool
) -> str:
    read = f"read the {n_messages} messages of the {n_chunks} complete chunks before the cut"
    short = isinstance(exc, _SHORT_READ)
    if data_end:
        how = "cut" if short else f"unreadable ({describe_error(exc)})"
        return f"the summary section is {how} at byte {offset} of {size}; every message was read"
    if offset >= size:
        return f"the file ends at byte {size} without its footer (recording not finished); {read}"
    stream.seek(offset)
    opcode = stream.read(1)[0]
    try:
        record = f"{Opcode(opcode).name.lower()} record"
    except ValueError:
        record = f"record of opcode {opcode:#04x}"
    if short:
        return f"cut inside a {record} at byte {offset} of {size} ({size - offset} bytes dropped); {read}"
    return f"the {record} at byte {offset} of {size} is unreadable ({describe_error(exc)}); {read}"


def _scan(stream: BinaryIO, path: str, size: int) -> DriveIndex:
    """Index a file by walking its records from the start, up to its footer or to the first unreadable record."""
    stream.seek(0)
    records = StreamReader(stream, emit_chunks=True).records
    summary, counts = Summary(), Counter()
    profile = ""
    log_times: list[int] = []  # first and last log time of each chunk (or loose message)
    n_chunks = loose_messages = 0
    data_end = False
    record_end = MAGIC_SIZE  # file offset after the last complete record
    failure: BaseException | None = None
    while True:
        try:
            record = next(records)
        except StopIteration:
            break
        except UNREADABLE as exc:
            failure = exc
            break
        if isinstance(record, Footer):
            break
        if isinstance(record, Chunk):
            try:
                has_messages = _add_chunk(summary, counts, record, stream.tell())
            except UNREADABLE as exc:
                failure = exc
                break
            if has_messages:
                n_chunks += 1
                log_times += [record.message_start_time, record.message_end_time]
        elif isinstance(record, Header):
            profile = record.profile
        elif isinstance(record, Schema):
            summary.schemas[record.id] = record
        elif isinstance(record, Channel):
            summary.channels[record.id] = record
        elif isinstance(record, Message):
            counts[record.channel_id] += 1
            loose_messages += 1
            log_times.append(record.log_time)
        elif isinstance(record, DataEnd):
            data_end = True
        record_end = stream.tell()
    start_ns, end_ns = (min(log_times), max(log_times)) if log_times else (None, None)
    index = DriveIndex(summary, profile, dict(counts), start_ns, end_ns)
    if failure is not None:
        cut = _cut_description(stream, size, record_end, failure, sum(counts.values()), n_chunks, data_end)
        if loose_messages and not data_end:
            raise DriveError(f"{path}: {cut}, but its messages are not in chunks, so none can be read")
        index.truncated = cut
        index.warnings.append(f"{path}: {'truncated' if isinstance(failure, _SHORT_READ) else 'damaged'}: {cut}")
    return index

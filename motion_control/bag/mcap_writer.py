"""An MCAP writer that appends a batch of messages at a time: the bytes of ``mcap.Writer``.

``mcap.writer.Writer`` (mcap 1.6) builds each message as a dataclass and writes it field by
field through a stream object: ~4 µs per message, the larger part of what a recorder beside a
1 kHz loop spends per message. This writer packs a message's record header with one
``struct`` call and keeps the chunk as a list of byte strings (~1 µs). Everything else, the
file's structure, is mcap's: the same records (``mcap.records``, written by the library), in
the same order, with the same chunking rule (a chunk is finished when it holds more than
``chunk_size`` bytes), zstd compression, message indexes, chunk indexes, statistics, metadata
indexes and summary offsets. For the same calls it writes the very bytes ``mcap.Writer``
writes (test_bags checks it), so any MCAP reader reads it as it reads theirs.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Sequence
from typing import IO

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import MCAP0_MAGIC

#: a Message record up to its data: opcode, record length, channel id, sequence, log time,
#: publish time (the MCAP specification's field order, little endian)
_MESSAGE = struct.Struct("<BQHIQQ")
_MESSAGE_FIELDS = _MESSAGE.size - 9  # the record length counts what follows opcode and length


class McapWriter:
    """``McapWriter(stream, chunk_size)``; ``start``, register schemas and channels,
    ``add_messages`` in batches, ``add_metadata``, ``finish``."""

    def __init__(self, stream: IO[bytes], chunk_size: int) -> None:
        self._stream = stream
        self._chunk_size = chunk_size
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._sequence: dict[int, int] = {}  # channel id -> the next message's sequence
        self._counts: dict[int, int] = {}  # channel id -> messages, in order of the first
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self.message_count = 0
        self.chunk_count = 0
        #: log times of the file's first and last message (0, 0 before any)
        self.start_time = self.end_time = 0
        self._new_chunk()

    def __repr__(self) -> str:
        return (f"McapWriter({self.message_count} messages, {len(self._channels)} channels, "
                f"{self.chunk_count} chunks finished, {self._size} bytes in the open one)")

    def times(self) -> tuple[int, int]:
        """(first, last) log time of every message so far, the open chunk's included."""
        if not self._chunk_messages:
            return self.start_time, self.end_time
        if not self.message_count:
            return self._chunk_start, self._chunk_end
        return min(self.start_time, self._chunk_start), max(self.end_time, self._chunk_end)

    # ------------------------------------------------------------------ records
    def start(self, profile: str, library: str) -> None:
        """The magic and the Header record."""
        self._stream.write(MCAP0_MAGIC)
        self._write_record(Header(profile, library))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """A Schema record (into the open chunk); return its id, 1, 2, ..."""
        schema = Schema(id=len(self._schemas) + 1, data=data, encoding=encoding, name=name)
        self._schemas.append(schema)
        self._add_to_chunk(schema)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str]) -> int:
        """A Channel record (into the open chunk); return its id, 1, 2, ..."""
        channel = Channel(id=len(self._channels) + 1, topic=topic,
                          message_encoding=message_encoding, schema_id=schema_id,
                          metadata=metadata)
        self._channels.append(channel)
        self._sequence[channel.id] = 0
        self._add_to_chunk(channel)
        return channel.id

    def add_messages(self, channel_id: int, messages: Sequence[tuple[bytes, int, int]]) -> None:
        """Append Message records of one channel, ``messages`` = [(data, log_time_ns,
        publish_time_ns), ...]; each gets the channel's next sequence number."""
        if not messages:
            return
        pack, opcode = _MESSAGE.pack, Opcode.MESSAGE.value
        seq = self._sequence[channel_id]
        index = self._index.get(channel_id)
        for data, log, pub in messages:
            if index is None:  # the channel's first message in this chunk
                index = self._index[channel_id] = []
            index += (log, self._size)
            self._parts += (pack(opcode, _MESSAGE_FIELDS + len(data), channel_id, seq,
                                 log, pub), data)
            self._size += _MESSAGE.size + len(data)
            seq += 1
            if not self._chunk_messages or log < self._chunk_start:
                self._chunk_start = log
            if log > self._chunk_end:
                self._chunk_end = log
            self._chunk_messages += 1
            if self._size > self._chunk_size:
                self._finish_chunk()
                index = None
        self._sequence[channel_id] = seq
        if channel_id not in self._counts:
            self._counts[channel_id] = 0
        self._counts[channel_id] += len(messages)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A Metadata record, outside any chunk, and its index."""
        offset = self._stream.tell()
        record = self._write_record(Metadata(name=name, metadata=data))
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(record),
                                                    name=name))

    def finish(self) -> None:
        """The open chunk, DataEnd, the summary (schemas, channels, statistics, chunk,
        attachment and metadata indexes, then their offsets) and the Footer."""
        self._finish_chunk()
        self._write_record(DataEnd(0))  # no data section CRC, as mcap.Writer's default
        summary_start = self._stream.tell()
        summary = RecordBuilder()
        offsets = []

        def group(opcode: Opcode, records) -> None:
            begin = summary.count
            for record in records:
                record.write(summary)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + begin,
                                         group_length=summary.count - begin))

        start, end = self.times()
        group(Opcode.SCHEMA, self._schemas)
        group(Opcode.CHANNEL, self._channels)
        group(Opcode.STATISTICS, [Statistics(
            attachment_count=0, channel_count=len(self._channels),
            channel_message_counts=dict(self._counts), chunk_count=self.chunk_count,
            message_count=self.message_count, metadata_count=len(self._metadata_indexes),
            message_start_time=start, message_end_time=end, schema_count=len(self._schemas))])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, [])  # an empty group, as mcap.Writer writes it
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        offsets_start = summary_start + summary.count
        for offset in offsets:
            offset.write(summary)
        data = summary.end()
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4, summary_start,
                                     offsets_start), zlib.crc32(data))
        self._stream.write(data)
        self._write_record(Footer(summary_start=summary_start, summary_offset_start=offsets_start,
                                  summary_crc=crc))
        self._stream.write(MCAP0_MAGIC)

    # ------------------------------------------------------------------ chunks
    def _new_chunk(self) -> None:
        self._parts: list[bytes] = []
        self._size = 0
        self._index: dict[int, list[int]] = {}  # channel id -> [log time, offset, ...]
        self._chunk_messages = self._chunk_start = self._chunk_end = 0

    def _add_to_chunk(self, record) -> None:
        data = _record_bytes(record)
        self._parts.append(data)
        self._size += len(data)
        if self._size > self._chunk_size:
            self._finish_chunk()

    def _finish_chunk(self) -> None:
        """Compress the open chunk into a Chunk record, then its message indexes (none are
        written while the chunk holds only schemas and channels)."""
        if not self._chunk_messages:
            return
        self.start_time, self.end_time = self.times()
        self.message_count += self._chunk_messages
        self.chunk_count += 1
        data = b"".join(self._parts)
        packed = zstandard.compress(data)
        chunk_start = self._stream.tell()
        chunk = self._write_record(Chunk(
            compression="zstd", data=packed, message_start_time=self._chunk_start,
            message_end_time=self._chunk_end, uncompressed_crc=zlib.crc32(data),
            uncompressed_size=len(data)))
        index_start = self._stream.tell()
        indexes, offsets = [], {}
        at = 0
        for channel_id, pairs in self._index.items():
            offsets[channel_id] = index_start + at
            n = len(pairs) * 8
            indexes.append(struct.pack(f"<BQHI{len(pairs)}Q", Opcode.MESSAGE_INDEX, 6 + n,
                                       channel_id, n, *pairs))
            at += 15 + n
        self._stream.write(b"".join(indexes))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=self._chunk_start, message_end_time=self._chunk_end,
            chunk_start_offset=chunk_start, chunk_length=len(chunk),
            message_index_offsets=offsets, message_index_length=at, compression="zstd",
            compressed_size=len(packed), uncompressed_size=len(data)))
        self._new_chunk()

    def _write_record(self, record) -> bytes:
        """Write one record to the stream in one write (a chunk is then flushed at once)."""
        data = _record_bytes(record)
        self._stream.write(data)
        return data


def _record_bytes(record) -> bytes:
    """One mcap.records record as its bytes (opcode, length, fields)."""
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()

"""Write a bag as rosbag2's MCAP storage does, without rosbag2.

MCAP profile ``ros2``; one schema per type (``ros2msg``, the complete definition text); one
channel per topic (``cdr``, its offered QoS in the channel metadata); zstd chunks; log and
publish times in ns. The MCAP file is written by ``McapWriter``: the bytes ``mcap.Writer``
writes, a batch of messages at a time. metadata.yaml (rosbag2 Jazzy, version 9) is written at
open and on close. Every large write (a finished chunk) is flushed to the OS at once, so a
recorder killed mid-run loses at most the chunk it was filling.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from motion_control.bag.definitions import full_text
from motion_control.bag.mcap_writer import McapWriter
from motion_control.bag.qos import profiles_yaml

CHUNK_SIZE = 128 * 1024  # bytes; what a SIGKILL can lose at most (rosbag2's default is 768 KiB)


class _ChunkFlushingFile:
    """A buffered file that flushes after each write of a chunk or more."""

    def __init__(self, path: Path, threshold: int) -> None:
        self._f = open(path, "wb")  # noqa: SIM115 - closed by close()
        self._threshold = threshold

    def write(self, data) -> int:
        n = self._f.write(data)
        if len(data) >= self._threshold:
            self._f.flush()
        return n

    def tell(self) -> int:
        return self._f.tell()

    def flush(self) -> None:
        self._f.flush()

    def close(self) -> None:
        self._f.close()


@dataclass
class _Topic:
    name: str
    type: str
    channel_id: int
    qos: list[dict[str, Any]]
    type_hash: str
    count: int = 0


@dataclass
class BagWriter:
    """``BagWriter(path)`` creates ``path/`` (which must not exist) and writes into it."""

    path: Path
    custom_data: dict[str, str] = field(default_factory=dict)
    chunk_size: int = CHUNK_SIZE

    def __post_init__(self) -> None:
        self.path = Path(self.path)
        if self.path.exists():
            raise FileExistsError(f"bag folder {self.path} already exists")
        self.path.mkdir(parents=True)
        self.file_name = f"{self.path.name}_0.mcap"
        self._file = _ChunkFlushingFile(self.path / self.file_name, min(4096, self.chunk_size))
        self._mcap = McapWriter(self._file, self.chunk_size)
        self._mcap.start(profile="ros2", library="motion_control")
        self._schemas: dict[str, int] = {}
        self.topics: dict[str, _Topic] = {}
        self.closed = False
        self._write_metadata()

    def add_topic(self, name: str, type_name: str, qos: list[dict[str, Any]] | None = None,
                  type_hash: str = "") -> None:
        """Declare a topic (its schema and channel); idempotent."""
        if name in self.topics:
            return
        if type_name not in self._schemas:
            self._schemas[type_name] = self._mcap.register_schema(
                type_name, "ros2msg", full_text(type_name).encode())
        qos = qos or []
        meta = {"offered_qos_profiles": profiles_yaml(qos)}
        if type_hash:
            meta["topic_type_hash"] = type_hash
        cid = self._mcap.register_channel(name, "cdr", self._schemas[type_name], meta)
        self.topics[name] = _Topic(name, type_name, cid, qos, type_hash)

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: int | None = None) -> None:
        """Append one serialized (CDR) message of a declared topic."""
        self.write_batch(topic, [(bytes(data), int(log_time_ns),
                                  int(publish_time_ns or log_time_ns))])

    def write_batch(self, topic: str, messages: list[tuple[bytes, int, int]]) -> None:
        """Append serialized (CDR) messages of a declared topic, ``messages`` = [(data,
        log_time_ns, publish_time_ns), ...] in the order taken."""
        t = self.topics[topic]
        self._mcap.add_messages(t.channel_id, messages)
        t.count += len(messages)

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    def metadata(self) -> dict[str, Any]:
        """metadata.yaml's content, as rosbag2 Jazzy writes it."""
        start, end = self._mcap.times()
        duration = end - start
        return {"rosbag2_bagfile_information": {
            "version": 9,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": self.message_count,
            "topics_with_message_count": [
                {"topic_metadata": {"name": t.name, "type": t.type,
                                    "serialization_format": "cdr",
                                    "offered_qos_profiles": t.qos,
                                    "type_description_hash": t.type_hash},
                 "message_count": t.count} for t in self.topics.values()],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [self.file_name],
            "files": [{"path": self.file_name,
                       "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration},
                       "message_count": self.message_count}],
            "custom_data": dict(self.custom_data),
            "ros_distro": "jazzy",
        }}

    def _write_metadata(self) -> None:
        text = yaml.safe_dump(self.metadata(), sort_keys=False)
        tmp = self.path / "metadata.yaml.tmp"
        tmp.write_text(text)
        tmp.replace(self.path / "metadata.yaml")

    def close(self) -> None:
        """Finish the MCAP summary and write the final metadata.yaml."""
        if self.closed:
            return
        self.closed = True
        self._mcap.add_metadata("rosbag2", {
            "serialized_metadata": yaml.safe_dump(self.metadata(), sort_keys=False)})
        self._mcap.finish()
        self._file.close()
        self._write_metadata()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

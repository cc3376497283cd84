"""Read a bag this package (or rosbag2's MCAP storage) wrote; a truncated one reads up to its
last complete chunk."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.exceptions import McapError
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader


class BagError(RuntimeError):
    """Not a bag, or a bag that cannot be read; the message says which and why."""


@dataclass(frozen=True)
class BagMessage:
    """One recorded message: serialized CDR bytes and its times (ns)."""

    topic: str
    type: str
    data: bytes
    log_time: int
    publish_time: int


@dataclass
class Bag:
    """A bag read whole: metadata.yaml (if any), the messages in file order, and whether the
    file ended before its summary (a recorder that was killed)."""

    path: Path
    mcap_path: Path
    metadata: dict[str, Any] | None
    messages: list[BagMessage] = field(default_factory=list)
    topics: dict[str, str] = field(default_factory=dict)  # name -> type
    definitions: dict[str, str] = field(default_factory=dict)  # type -> ros2msg text
    qos: dict[str, str] = field(default_factory=dict)  # name -> offered_qos_profiles YAML
    truncated: bool = False

    def on(self, topic: str) -> list[BagMessage]:
        return [m for m in self.messages if m.topic == topic]

    @property
    def custom_data(self) -> dict[str, str]:
        info = (self.metadata or {}).get("rosbag2_bagfile_information", {})
        return dict(info.get("custom_data") or {})


def _find_mcap(path: Path) -> tuple[Path, dict[str, Any] | None]:
    if path.is_file() and path.suffix == ".mcap":
        return path, None
    if not path.is_dir():
        raise BagError(f"{path} is neither a bag folder nor an .mcap file")
    meta_file = path / "metadata.yaml"
    metadata = None
    if meta_file.is_file():
        try:
            metadata = yaml.safe_load(meta_file.read_text())
            info = metadata["rosbag2_bagfile_information"]
            files = info["relative_file_paths"]
        except (yaml.YAMLError, KeyError, TypeError) as exc:
            raise BagError(f"{meta_file} is not rosbag2 metadata: {exc}") from exc
        if info.get("storage_identifier") != "mcap":
            raise BagError(f"{path} uses storage {info.get('storage_identifier')!r}, not mcap")
        mcap_path = path / files[0]
    else:
        found = sorted(path.glob("*.mcap"))
        if not found:
            raise BagError(f"{path} is not a bag: no metadata.yaml and no .mcap file")
        mcap_path = found[0]
    if not mcap_path.is_file():
        raise BagError(f"{path}: metadata.yaml names {mcap_path.name}, which is missing")
    return mcap_path, metadata


def read_bag(path: str | Path) -> Bag:
    """All messages of a bag folder (or an .mcap file), in file order."""
    path = Path(path)
    mcap_path, metadata = _find_mcap(path)
    bag = Bag(path, mcap_path, metadata)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    footer = False
    with open(mcap_path, "rb") as f:
        if f.read(8) != b"\x89MCAP0\r\n":
            raise BagError(f"{mcap_path} is not an MCAP file (bad magic)")
        f.seek(0)
        try:
            for rec in StreamReader(f).records:
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec
                    bag.definitions[rec.name] = rec.data.decode(errors="replace")
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                    schema = schemas.get(rec.schema_id)
                    bag.topics[rec.topic] = schema.name if schema else ""
                    bag.qos[rec.topic] = rec.metadata.get("offered_qos_profiles", "")
                elif isinstance(rec, Message):
                    ch = channels[rec.channel_id]
                    bag.messages.append(BagMessage(ch.topic, bag.topics[ch.topic],
                                                   bytes(rec.data), rec.log_time,
                                                   rec.publish_time))
                elif type(rec).__name__ == "Footer":
                    footer = True
        except McapError:
            bag.truncated = True  # EndOfFile or a cut record: keep what came before
        except KeyError as exc:
            raise BagError(f"{mcap_path}: a message refers to an undeclared channel") from exc
    bag.truncated = bag.truncated or not footer
    return bag

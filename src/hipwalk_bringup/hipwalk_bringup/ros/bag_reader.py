"""Reading a bag of a hipwalk run: metadata and decoded messages, also of a bag cut short. No ROS in here.

:func:`read_bag` reads a closed bag with rosbags' reader and the type store
of :func:`hipwalk_bringup.ros.typestore.hipwalk_typestore`. A bag whose
recording was killed (no metadata.yaml, no MCAP summary;
:mod:`hipwalk_bringup.ros.bag_writer` says what such a bag holds), or whose
``.mcap`` was cut, is read record by record (:func:`read_unfinished`: the
mcap library's non-seeking reader, every complete chunk), and
``metadata["recovered"]`` says what was recovered and how many bytes of the
file's tail (a record cut short) could not be.
"""
from __future__ import annotations

import dataclasses
import json
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

from hipwalk_bringup.ros.bag_topics import ROLE_OF_TYPE
from hipwalk_bringup.ros.typestore import hipwalk_typestore


@dataclass
class TopicData:
    """One topic of a bag: type, receive times (ns) and decoded messages, in bag order."""

    name: str
    msgtype: str
    times_ns: list[int] = dataclasses.field(default_factory=list)
    messages: list[Any] = dataclasses.field(default_factory=list)

    @property
    def role(self) -> str | None:
        return ROLE_OF_TYPE.get(self.msgtype)

    @property
    def leg(self) -> str | None:
        """Leg namespace ('' single leg) of a per-leg topic, from its name; None for /clock."""
        if self.role in (None, "clock"):
            return None
        depth = 2 if self.role != "joint_states" else 1  # hip/<x> vs joint_states
        return self.name.rsplit("/", depth)[0].strip("/")


@dataclass
class Bag:
    """A bag read by :func:`read_bag`."""

    path: Path
    metadata: dict
    topics: dict[str, TopicData]

    @property
    def custom_data(self) -> dict[str, str]:
        return self.metadata.get("custom_data") or {}

    def custom_json(self, key: str, default: Any = None) -> Any:
        """A custom_data entry written as JSON (``default`` if absent or not JSON)."""
        text = self.custom_data.get(key)
        if text is None:
            return default
        try:
            return json.loads(text)
        except ValueError:
            return default

    @property
    def name(self) -> str:
        return self.path.name


def read_metadata(path: str | Path) -> dict:
    """``rosbag2_bagfile_information`` of a bag folder's metadata.yaml."""
    meta_path = Path(path) / "metadata.yaml"
    if not meta_path.is_file():
        raise FileNotFoundError(f"{path}: no metadata.yaml (not a rosbag2 bag, or its recording "
                                "was killed: see `ros2 bag reindex`)")
    from hipwalk_control.core.params import read_yaml

    document = read_yaml(meta_path)  # ConfigError (a ValueError): not UTF-8, not YAML
    if not isinstance(document, dict) or "rosbag2_bagfile_information" not in document:
        raise ValueError(f"{meta_path}: not a rosbag2 metadata file")
    return document["rosbag2_bagfile_information"]


def read_unfinished(path: str | Path, topics: Iterable[str] | None = None) -> Bag:
    """Read a bag whose recording was killed (an ``.mcap`` without summary or metadata.yaml).

    Record by record with the mcap library's non-seeking reader: every
    complete chunk is read; the first record cut short (the chunk that was
    open when the recorder died) ends the reading. ``metadata["recovered"]``
    reports what was read: messages, the file's size, the bytes decoded and
    the bytes of the tail lost (``lost_bytes``), and why reading stopped.

    Parameters
    ----------
    path : str or Path
        The bag folder (holding one ``.mcap``) or the ``.mcap`` file.
    topics : iterable of str, optional
        Topics to decode (default: all).
    """
    from mcap.exceptions import McapError
    from mcap.records import Channel, Chunk, Message, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk

    path = Path(path)
    files = [path] if path.is_file() else sorted(path.glob("*.mcap"))
    if len(files) != 1:
        raise FileNotFoundError(f"{path}: expected one .mcap file, found {len(files)}")
    folder = files[0].parent
    store = hipwalk_typestore()
    wanted = None if topics is None else set(topics)
    schemas: dict[int, str] = {}
    channels: dict[int, TopicData] = {}
    data: dict[str, TopicData] = {}
    messages = 0
    chunks = 0
    decoded_bytes = 0
    stopped = "end of file"
    size = files[0].stat().st_size
    with open(files[0], "rb") as stream:
        reader = StreamReader(stream, emit_chunks=True, validate_crcs=True)
        try:
            for outer in reader.records:
                if isinstance(outer, Chunk):  # complete, or the reader had raised
                    chunks += 1
                    inner = breakup_chunk(outer, validate_crc=True)
                else:
                    inner = [outer]
                for record in inner:
                    if isinstance(record, Schema):
                        schemas[record.id] = record.name
                    elif isinstance(record, Channel):
                        msgtype = schemas.get(record.schema_id, "")
                        channels[record.id] = data.setdefault(record.topic,
                                                              TopicData(record.topic, msgtype))
                    elif isinstance(record, Message):
                        topic = channels.get(record.channel_id)
                        if topic is None:
                            continue
                        messages += 1
                        if (wanted is None or topic.name in wanted) \
                                and topic.msgtype in store.fielddefs:
                            topic.times_ns.append(record.log_time)
                            topic.messages.append(store.deserialize_cdr(record.data,
                                                                        topic.msgtype))
                decoded_bytes = stream.tell()
            decoded_bytes = stream.tell()  # the footer's closing magic is no record
        # A record cut short: the mcap library raises these, or struct.error when the
        # cut falls inside a length field.
        except (McapError, EOFError, ValueError, struct.error) as exc:
            stopped = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
    if decoded_bytes == size:
        stopped = "end of file"  # the reader asked for a next record at a record's end
    recovered = {"messages": messages, "chunks": chunks, "file_bytes": size,
                 "decoded_bytes": decoded_bytes, "lost_bytes": size - decoded_bytes,
                 "stopped": stopped}
    return Bag(folder, {"recovered": recovered}, data)


def read_bag(path: str | Path, topics: Iterable[str] | None = None) -> Bag:
    """Read a bag: metadata and the decoded messages of ``topics`` (default: all).

    Uses rosbags' reader and the type store of :func:`hipwalk_typestore`;
    topics of types it cannot decode are listed with no messages. A bag
    without metadata.yaml (its recording was killed) is read by
    :func:`read_unfinished`, and so is a bag whose ``.mcap`` rosbags cannot
    read (cut short: no footer, no summary), with its metadata.yaml; then
    ``metadata["recovered"]`` says what was read and what was cut.

    Raises
    ------
    FileNotFoundError, ValueError
        One line: not a bag, or one that cannot be read at all.
    """
    path = Path(path)
    if path.is_dir() and not (path / "metadata.yaml").exists() and any(path.glob("*.mcap")):
        return read_unfinished(path, topics)
    metadata = read_metadata(path)
    from rosbags.rosbag2 import ReaderError

    try:
        return _read_complete(path, metadata, topics)
    # The file is damaged (rosbags reads a cut length with ord(b'') too: TypeError).
    except (ReaderError, struct.error, EOFError, ValueError, TypeError) as exc:
        if len(list(path.glob("*.mcap"))) != 1:
            raise ValueError(f"{path}: cannot read the bag ({type(exc).__name__}: {exc})") from None
        unfinished = read_unfinished(path, topics)
        return Bag(path, {**metadata, "recovered": unfinished.metadata["recovered"]},
                   unfinished.topics)


def _read_complete(path: Path, metadata: dict, topics: Iterable[str] | None) -> Bag:
    """A closed bag read with rosbags' (indexed) reader."""
    from rosbags.rosbag2 import Reader

    store = hipwalk_typestore()
    wanted = None if topics is None else set(topics)
    data: dict[str, TopicData] = {}
    with Reader(path) as reader:
        connections = []
        for connection in reader.connections:
            data.setdefault(connection.topic, TopicData(connection.topic, connection.msgtype))
            if (wanted is None or connection.topic in wanted) \
                    and connection.msgtype in store.fielddefs:
                connections.append(connection)
        deserialize = store.deserialize_cdr
        if connections:
            for connection, timestamp, raw in reader.messages(connections=connections):
                topic = data[connection.topic]
                topic.times_ns.append(timestamp)
                topic.messages.append(deserialize(raw, connection.msgtype))
    return Bag(path, metadata, data)

"""Bags of hipwalk runs: names, topics, writing and reading rosbag2 (MCAP). No ROS in here.

A bag is a rosbag2 folder as ROS 2 Jazzy writes it: ``metadata.yaml``
(rosbag2 version 9) beside one MCAP file, every message stored as the CDR
bytes that arrived (never re-serialised), each channel carrying its message
definition (the ``.msg`` text with its comments, dependencies appended as
rosbag2 does) and the RIHS01 type hash. ``ros2 bag info``, Foxglove,
PlotJuggler, ``rosbags`` and the ``mcap`` tools open it. The writing is done
by `rosbags <https://gitlab.com/ternaris/rosbags>`_; this module adds

* :func:`bag_name`, :func:`graph_topics`, :func:`select_topics`,
  :func:`check_target`: the ROS-free decisions of the recorder;
* :func:`hipwalk_typestore`, :func:`message_definition`: the Jazzy type
  store with hipwalk's own messages, registered from their installed ``.msg``;
* :class:`ReceptionStats`: what DDS's publication sequence numbers say about
  loss (each publisher numbers its messages 1, 2, 3, ...);
* :class:`BagWriter`: a writer thread behind a queue, so that taking
  messages off the network never waits for the disk;
* :func:`read_bag`: a bag's metadata and decoded messages, for the report.

What an interrupted recording leaves
------------------------------------
SIGINT or SIGTERM: the recorder finishes normally (queue written, MCAP
summary and footer, ``metadata.yaml``): a complete bag of everything
received. SIGKILL cannot be caught: the folder then holds the ``.mcap``
without summary, footer and ``metadata.yaml``. Its header, schemas and
channels are in the file before the first message is taken
(:meth:`BagWriter.start`), and every chunk is handed to the OS as soon as it
is closed, at 1 MiB or when its first message is :data:`CHUNK_PERIOD_S`
(0.5 s) old, whichever comes first: all of it is intact and readable record
by record (``mcap`` non-seeking reader, ``mcap recover``, or ``ros2 bag
reindex`` to rebuild ``metadata.yaml``). Lost are the open chunk (at most
the last 0.5 s of messages written) and the writer's queue (messages taken,
not yet written; normally none). A power cut also loses what the OS had not
yet written to the disk (nothing is fsync'ed). :func:`read_bag` reads such a
bag that way (:func:`read_unfinished`: the mcap library's non-seeking
reader, every complete chunk) and says what it recovered and how many bytes
of the file's tail (a record cut short) it could not
(``metadata["recovered"]``); a bag whose metadata.yaml survived but whose
``.mcap`` was cut is read the same way.
"""
from __future__ import annotations

import collections
import dataclasses
import datetime as _dt
import json
import os
import struct
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence


#: Message types of hipwalk_msgs (their .msg files are registered in the type store).
HIPWALK_TYPES = ("hipwalk_msgs/msg/ForceState", "hipwalk_msgs/msg/HipSensors",
                 "hipwalk_msgs/msg/HipTorque", "hipwalk_msgs/msg/ValveCommand")

#: The role of a topic in a leg's graph, from its message type (names may be remapped).
ROLE_OF_TYPE = {
    "hipwalk_msgs/msg/HipSensors": "sensors",
    "sensor_msgs/msg/JointState": "joint_states",
    "hipwalk_msgs/msg/HipTorque": "torque",
    "hipwalk_msgs/msg/ForceState": "force",
    "hipwalk_msgs/msg/ValveCommand": "valve_command",
    "rosgraph_msgs/msg/Clock": "clock",
}

#: rosbag2 writes an infinite QoS duration as this (sec, nsec) pair.
INFINITE_DURATION = (9223372036, 854775807)

#: 80 '=' between the definitions of a message and its dependencies (rosbag2's format).
DEFINITION_SEPARATOR = "=" * 80


class TargetError(ValueError):
    """The bag folder cannot be created (one-line reason)."""


def leg_names(n_legs: int) -> list[str]:
    """Leg namespaces: ``['']`` for one leg (un-namespaced), ``['left', 'right']`` for two."""
    if n_legs == 1:
        return [""]
    if n_legs == 2:
        return ["left", "right"]
    raise ValueError(f"number of legs must be 1 or 2, got {n_legs!r}")


def bag_name(gait: str, n_legs: int, when: _dt.datetime | None = None) -> str:
    """Default bag folder name: date and time, gait, leg count (``2026-03-01_14-05-09_average_1leg``)."""
    leg_names(n_legs)  # validates
    when = _dt.datetime.now() if when is None else when
    return f"{when:%Y-%m-%d_%H-%M-%S}_{gait}_{n_legs}leg"


@dataclass(frozen=True)
class TopicSpec:
    """One topic to record, with the QoS its publisher offers.

    Attributes
    ----------
    name : str
        Absolute topic name (``/left/hip/torque``).
    msgtype : str
        ``pkg/msg/Name``.
    reliable : bool
        The publisher is reliable (else best effort); the recorder matches it.
    depth : int
        The publisher's history depth (recorded as the offered QoS).
    leg : str or None
        The leg namespace ('' for the single leg), None for graph-wide topics (``/clock``).
    """

    name: str
    msgtype: str
    reliable: bool
    depth: int
    leg: str | None = None

    @property
    def role(self) -> str | None:
        return ROLE_OF_TYPE.get(self.msgtype)


def graph_topics(legs: Sequence[str], per_leg: Iterable[tuple[str, str, bool, int]],
                 shared: Iterable[tuple[str, str, bool, int]] = ()) -> list[TopicSpec]:
    """Every topic of the graph: each per-leg topic under each leg namespace, then the shared ones.

    Parameters
    ----------
    legs
        Leg namespaces (:func:`leg_names`).
    per_leg
        ``(relative name, msgtype, reliable, depth)`` of each leg topic (``hip/sensors``).
    shared
        ``(absolute name, msgtype, reliable, depth)`` of graph-wide topics (``/clock``).
    """
    per_leg = list(per_leg)
    specs = [TopicSpec(f"/{leg}/{name}" if leg else f"/{name}", msgtype, reliable, depth, leg)
             for leg in legs for name, msgtype, reliable, depth in per_leg]
    specs += [TopicSpec(name, msgtype, reliable, depth, None)
              for name, msgtype, reliable, depth in shared]
    return specs


def select_topics(available: Sequence[TopicSpec], requested: Sequence[str] | None
                  ) -> tuple[list[TopicSpec], list[str]]:
    """The requested topics (all when ``requested`` is empty or None).

    Returns the known specs in the order requested and the requested names
    that are not among ``available`` (the recorder looks those up on the
    graph). A name without a leading slash is taken as absolute.
    """
    if not requested:
        return list(available), []
    by_name = {spec.name: spec for spec in available}
    chosen: list[TopicSpec] = []
    unknown: list[str] = []
    for name in requested:
        name = name if name.startswith("/") else "/" + name
        if name in by_name:
            if by_name[name] not in chosen:
                chosen.append(by_name[name])
        elif name not in unknown:
            unknown.append(name)
    return chosen, unknown


def check_target(bag_path: str | Path) -> Path:
    """Refuse a bag folder that exists or cannot be created, with the reason.

    Creates the parent folder if needed and proves it writable by creating
    (and removing) a file in it, so a read-only file system or a parent that
    is a file is found before the run, not after it.

    Raises
    ------
    TargetError
        One line: what is wrong with ``bag_path``.
    """
    path = Path(bag_path)
    if path.exists() or path.is_symlink():
        raise TargetError(f"bag folder {path} exists already (a bag is never overwritten): "
                          "choose another name or remove it")
    parent = path.parent
    if parent.exists() and not parent.is_dir():
        raise TargetError(f"cannot write bag {path}: {parent} is not a folder")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise TargetError(f"cannot create {parent}: {exc.strerror or exc}") from None
    if not parent.is_dir():
        raise TargetError(f"cannot write bag {path}: {parent} is not a folder")
    try:
        fd, probe = tempfile.mkstemp(prefix=".hipwalk-write-test-", dir=parent)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise TargetError(f"cannot write in {parent}: {exc.strerror or exc}") from None
    return path


#: Fast DDS profile of recorded runs (beside the YAML files; see its comments).
RECORDING_PROFILE = "fastdds_recording.xml"


def recording_profile() -> Path:
    """The installed Fast DDS profile of recorded runs."""
    from hipwalk_control.core.config_location import config_dir

    return config_dir() / RECORDING_PROFILE


def use_recording_profile(environ: dict, recorder: bool) -> str:
    """Point Fast DDS at :func:`recording_profile` in ``environ``, unless a profile is set already.

    ``recorder``: also let the recorder's readers take their QoS from it (no
    data sharing). Returns the profile file in use ('' if none).
    """
    profile = str(recording_profile())
    if not Path(profile).is_file():
        return environ.get("FASTRTPS_DEFAULT_PROFILES_FILE", "")
    environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", profile)
    if recorder and environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == profile:
        environ["RMW_FASTRTPS_USE_QOS_FROM_XML"] = "1"
    return environ["FASTRTPS_DEFAULT_PROFILES_FILE"]


# ----------------------------------------------------------------------------
# Types
# ----------------------------------------------------------------------------

def _share_dirs() -> list[Path]:
    """Folders that may hold ``<pkg>/msg/<Name>.msg`` (ament index, then the source tree)."""
    dirs: list[Path] = []
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / "share")
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / "src" / "hipwalk_msgs" / "msg").is_dir():
            dirs.append(parent / "src")  # source tree: src/hipwalk_msgs/msg
            break
    return dirs


def find_msg_file(msgtype: str) -> Path | None:
    """The installed ``.msg`` file of ``pkg/msg/Name`` (None if not found)."""
    pkg, _, name = msgtype.partition("/msg/")
    if not name:
        return None
    try:  # the ament index knows installed packages even without AMENT_PREFIX_PATH tricks
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
        try:
            candidate = Path(get_package_share_directory(pkg)) / "msg" / f"{name}.msg"
            if candidate.is_file():
                return candidate
        except PackageNotFoundError:
            pass
    except ImportError:
        pass
    for share in _share_dirs():
        candidate = share / pkg / "msg" / f"{name}.msg"
        if candidate.is_file():
            return candidate
    return None


_TYPESTORE = None


def hipwalk_typestore():
    """rosbags' ROS 2 Jazzy type store with hipwalk_msgs registered from their ``.msg`` text."""
    global _TYPESTORE
    if _TYPESTORE is None:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        store = get_typestore(Stores.ROS2_JAZZY)
        types: dict = {}
        for msgtype in HIPWALK_TYPES:
            path = find_msg_file(msgtype)
            if path is None:
                raise FileNotFoundError(f"cannot find the .msg file of {msgtype} "
                                        "(source install/setup.bash)")
            types.update(get_types_from_msg(path.read_text(encoding="utf-8"), msgtype))
        store.register(types)
        _TYPESTORE = store
    return _TYPESTORE


def _dependencies(store, msgtype: str) -> list[str]:
    """Nested message types of ``msgtype``, depth first, each once (rosbag2's order)."""
    order: list[str] = []

    def visit(name: str) -> None:
        for _, (kind, detail) in store.fielddefs[name][1]:
            nested = _nested_name(kind, detail)
            if nested is not None and nested not in order:
                order.append(nested)
                visit(nested)

    visit(msgtype)
    return order


def _nested_name(kind, detail) -> str | None:
    from rosbags.interfaces import Nodetype

    if kind == Nodetype.NAME:
        return detail
    if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        inner_kind, inner_detail = detail[0]
        return inner_detail if inner_kind == Nodetype.NAME else None
    return None


def message_definition(store, msgtype: str) -> str:
    """The ``ros2msg`` definition rosbag2 embeds: the ``.msg`` text, then each dependency.

    The original ``.msg`` files (with their comments) are used where
    installed, rosbags' generated text otherwise.
    """
    def text_of(name: str) -> str:
        path = find_msg_file(name)
        if path is not None:
            return path.read_text(encoding="utf-8").rstrip("\n")
        generated, _ = store.generate_msgdef(name, ros_version=2)
        return generated.split("\n" + DEFINITION_SEPARATOR + "\n", 1)[0].rstrip("\n")

    parts = [text_of(msgtype)]
    for dependency in _dependencies(store, msgtype):
        short = dependency.replace("/msg/", "/")
        parts.append(f"{DEFINITION_SEPARATOR}\nMSG: {short}\n{text_of(dependency)}")
    return "\n".join(parts) + "\n"


def offered_qos(reliable: bool, depth: int):
    """A rosbags QoS record of a volatile keep-last publisher (infinite deadline etc.)."""
    from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability, QosTime)

    infinite = QosTime(*INFINITE_DURATION)
    return Qos(history=QosHistory.KEEP_LAST, depth=int(depth),
               reliability=QosReliability.RELIABLE if reliable else QosReliability.BEST_EFFORT,
               durability=QosDurability.VOLATILE, deadline=infinite, lifespan=infinite,
               liveliness=QosLiveliness.AUTOMATIC, liveliness_lease_duration=infinite,
               avoid_ros_namespace_conventions=False)


# ----------------------------------------------------------------------------
# Reception statistics
# ----------------------------------------------------------------------------

@dataclass
class ReceptionStats:
    """What one topic's publication sequence numbers say about loss.

    DDS numbers each publisher's messages 1, 2, 3, ... and hands the number
    to the subscriber with each message. With one publisher per topic (as in
    hipwalk) a gap is a lost message and ``first - 1`` messages were sent
    before the recorder heard the publisher. With several publishers the
    numbers interleave and ``ordered`` turns False (counts stay valid).
    """

    received: int = 0
    first: int | None = None
    last: int | None = None
    gaps: int = 0           # messages missing between first and last
    ordered: bool = True

    def update(self, sequence: int | None) -> None:
        """Count one received message with its publication sequence number (None: unknown)."""
        self.received += 1
        if sequence is None or sequence <= 0:
            self.ordered = False
            return
        if self.last is None:
            self.first = self.last = sequence
            return
        if sequence > self.last:
            self.gaps += sequence - self.last - 1
            self.last = sequence
        else:
            self.ordered = False

    def as_dict(self) -> dict[str, Any]:
        """Plain values: received, first/last publication number, lost before/within, ordered."""
        ordered = self.ordered and self.first is not None
        return {
            "received": self.received,
            "first_publication": self.first,
            "last_publication": self.last,
            "missed_before_first": (self.first - 1) if ordered else None,
            "lost_between": self.gaps if ordered else None,
            "ordered": ordered,
        }


# ----------------------------------------------------------------------------
# Writing
# ----------------------------------------------------------------------------

#: The longest a written message stays in the open chunk (in this process's memory)
#: before the chunk is closed and handed to the OS, s: what a SIGKILL can lose, with the queue.
CHUNK_PERIOD_S = 0.5


class BagWriter:
    """A rosbag2 (version 9, MCAP) writer fed through a queue by any thread.

    :meth:`put` only appends to a queue (constant time, no lock held while
    writing); a writer thread empties it into rosbags' MCAP writer. :meth:`close`
    writes what is queued, the MCAP summary and footer and ``metadata.yaml``.

    What survives a SIGKILL: :meth:`start` writes the MCAP header, schemas
    and channels to the file and flushes them to the OS before any message
    is taken; the writer thread closes the open chunk when it reaches
    rosbags' 1 MiB or when it is ``chunk_period_s`` old, whichever comes
    first, and flushes every closed chunk to the OS at once. rosbags keeps
    the open chunk in memory and closes it by size only, and held the
    schemas and channels in it too, so a recorder killed in its first
    second left an empty file.

    Parameters
    ----------
    path : str or Path
        The bag folder (must not exist; see :func:`check_target`).
    store
        Type store (:func:`hipwalk_typestore`).
    chunk_period_s : float
        The longest a written message waits in the open chunk, s (:data:`CHUNK_PERIOD_S`).
    clock : callable
        Seconds, for ``chunk_period_s`` (``time.monotonic``; a test passes its own).
    """

    def __init__(self, path: str | Path, store=None, chunk_period_s: float = CHUNK_PERIOD_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        if not chunk_period_s > 0.0:
            raise ValueError(f"chunk_period_s must be > 0, got {chunk_period_s!r}")
        self.path = check_target(path)
        self._store = store if store is not None else hipwalk_typestore()
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._storage = self._writer.storage  # rosbags' McapWriter: its file, open chunk, chunks
        if not all(hasattr(self._storage, name) for name in ("bio", "chunk", "chunks",
                                                             "close_chunk")):
            self._writer.abort()
            raise RuntimeError("rosbags' MCAP writer has no bio/chunk/chunks/close_chunk: the "
                               "pinned rosbags version changed it")
        self._chunk_period_s = float(chunk_period_s)
        self._clock = clock
        self._chunk_opened = 0.0  # clock() when the open chunk took its first message
        self._chunks_flushed = 0
        self._connections: list = []
        self.counts: list[int] = []
        self._queue: collections.deque = collections.deque()
        self._closing = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None
        self.max_queued = 0

    @property
    def mcap_path(self) -> Path:
        return self.path / f"{self.path.name}.mcap"

    def add_topic(self, spec: TopicSpec, offered: Sequence | None = None) -> int:
        """Register a topic (before :meth:`start`); returns its index for :meth:`put`."""
        if self._thread is not None:
            raise RuntimeError("add_topic after start")
        if spec.msgtype not in self._store.fielddefs:
            raise ValueError(f"{spec.name}: message type {spec.msgtype} is unknown to the "
                             "type store (not a Jazzy standard type nor hipwalk_msgs)")
        connection = self._writer.add_connection(
            spec.name, spec.msgtype, msgdef=message_definition(self._store, spec.msgtype),
            rihs01=self._store.hash_rihs01(spec.msgtype), serialization_format="cdr",
            offered_qos_profiles=list(offered) if offered is not None
            else [offered_qos(spec.reliable, spec.depth)])
        self._connections.append(connection)
        self.counts.append(0)
        return len(self._connections) - 1

    def set_custom_data(self, key: str, value: str) -> None:
        """A ``custom_data`` entry of metadata.yaml (set before :meth:`close`)."""
        self._writer.set_custom_data(key, value)

    def start(self) -> None:
        """Write header, schemas and channels to the file, flushed to the OS; start the writer thread.

        Call it once every topic is added and before the first :meth:`put`.
        """
        self._write_definitions()
        self._thread = threading.Thread(target=self._run, name="bag-writer", daemon=True)
        self._thread.start()

    def _write_definitions(self) -> None:
        """Move the schema and channel records out of rosbags' open chunk into the file.

        The MCAP format allows them outside chunks (the summary written at
        close lists them again); outside, they are on disk from the start.
        """
        chunk = self._storage.chunk
        if chunk.msgs:
            raise RuntimeError("messages written before start")
        records = chunk.bio.getvalue()
        chunk.bio.seek(0)
        chunk.bio.truncate()
        self._storage.bio.write(records)
        self._storage.bio.flush()

    def _sync_chunks(self) -> None:
        """Close the open chunk once it is ``chunk_period_s`` old; flush each closed chunk."""
        storage = self._storage
        if storage.chunk.msgs and self._clock() - self._chunk_opened >= self._chunk_period_s:
            storage.close_chunk()
        if len(storage.chunks) != self._chunks_flushed:  # closed here or by rosbags (1 MiB)
            storage.bio.flush()
            self._chunks_flushed = len(storage.chunks)

    def put(self, index: int, timestamp_ns: int, data: bytes) -> None:
        """Queue one message (CDR bytes) of topic ``index`` received at ``timestamp_ns``."""
        self._queue.append((index, timestamp_ns, data))

    @property
    def queued(self) -> int:
        return len(self._queue)

    def _run(self) -> None:
        queue = self._queue
        connections = self._connections
        counts = self.counts
        write = self._writer.write
        storage = self._storage
        try:
            while True:
                try:
                    index, timestamp_ns, data = queue.popleft()
                except IndexError:
                    if self._closing.is_set():
                        return
                    self._sync_chunks()  # also while nothing comes: the tail reaches the disk
                    time.sleep(0.002)
                    continue
                if not storage.chunk.msgs:
                    self._chunk_opened = self._clock()
                write(connections[index], timestamp_ns, data)
                counts[index] += 1
                self._sync_chunks()
                if len(queue) > self.max_queued:
                    self.max_queued = len(queue)
        except BaseException as exc:  # disk full, ...: kept for the recorder to report
            self.error = exc

    def close(self) -> list[int]:
        """Write what is queued, then the summary and metadata.yaml; returns the counts per topic."""
        self._closing.set()
        if self._thread is not None:
            self._thread.join()
        else:
            self._closing.set()
            self._run()
        if self.error is not None:
            try:
                self._writer.close()
            except Exception:
                self._writer.abort()
            raise OSError(f"writing {self.path} failed: {self.error}") from self.error
        self._close_as_jazzy()
        return list(self.counts)

    def _close_as_jazzy(self) -> None:
        """Close rosbags' writer, with ``ros_distro: jazzy`` where it writes its own name.

        rosbags (0.10) hard-codes ``ros_distro: rosbags`` into both copies of
        the bag's metadata: the MCAP's ``rosbag2`` metadata record (what
        ``ros2 bag reindex`` reads back) and ``metadata.yaml``. ``ros2 bag``
        writes the distro it runs on; the messages of these bags are Jazzy's,
        so both copies say ``jazzy``. The text is rosbags' YAML, changed in
        that one line only.
        """
        storage = self._writer.storage
        close_storage = storage.close

        def close_with_distro(version: int, metadata: str) -> None:
            close_storage(version, _as_jazzy(metadata))

        storage.close = close_with_distro
        self._writer.close()
        meta_path = self.path / "metadata.yaml"
        meta_path.write_text(_as_jazzy(meta_path.read_text(encoding="utf-8")), encoding="utf-8")


ROS_DISTRO = "jazzy"


def _as_jazzy(metadata_yaml: str) -> str:
    """rosbags' metadata text with its ``ros_distro`` line set to :data:`ROS_DISTRO`."""
    lines = metadata_yaml.split("\n")
    hits = [i for i, line in enumerate(lines) if line.strip() == "ros_distro: rosbags"]
    if len(hits) != 1:
        raise RuntimeError("rosbags' metadata has no single 'ros_distro: rosbags' line: "
                           "the pinned rosbags version changed its format")
    i = hits[0]
    lines[i] = lines[i].replace("ros_distro: rosbags", f"ros_distro: {ROS_DISTRO}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------
# Reading
# ----------------------------------------------------------------------------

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

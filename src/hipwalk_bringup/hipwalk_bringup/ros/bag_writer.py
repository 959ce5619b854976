"""Writing a bag of a hipwalk run: rosbag2 (version 9, MCAP) through a writer thread. No ROS in here.

A bag is a rosbag2 folder as ROS 2 Jazzy writes it: ``metadata.yaml``
(rosbag2 version 9) beside one MCAP file, every message stored as the CDR
bytes that arrived (never re-serialised), each channel carrying its message
definition and the RIHS01 type hash (:mod:`hipwalk_bringup.ros.typestore`).
``ros2 bag info``, Foxglove, PlotJuggler, ``rosbags`` and the ``mcap`` tools
open it. The writing is done by `rosbags <https://gitlab.com/ternaris/rosbags>`_;
:class:`BagWriter` puts a queue and a thread in front of it, so that taking
messages off the network never waits for the disk.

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
yet written to the disk (nothing is fsync'ed).
:func:`hipwalk_bringup.ros.bag_reader.read_bag` reads such a bag that way.
"""
from __future__ import annotations

import collections
import threading
import time
from pathlib import Path
from typing import Callable, Sequence

from hipwalk_bringup.ros.bag_names import check_target
from hipwalk_bringup.ros.bag_topics import TopicSpec
from hipwalk_bringup.ros.typestore import hipwalk_typestore, message_definition

#: rosbag2 writes an infinite QoS duration as this (sec, nsec) pair.
INFINITE_DURATION = (9223372036, 854775807)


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

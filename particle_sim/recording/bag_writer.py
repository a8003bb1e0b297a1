"""rosbag2 bag directory writer: ``metadata.yaml`` beside split MCAP files ``<name>_N.mcap``.

The layout of ``ros2 bag record -s mcap -o DIR --max-bag-size B --max-bag-duration S``: each
split is a complete MCAP written by :class:`~particle_sim.recording.mcap_writer.McapRecorder`
(the same profile, schemas and chunking), and ``metadata.yaml`` (:mod:`.bag_metadata`) lists the
files with their message counts and times.

Splitting happens between messages, in :meth:`BagRecorder.write`: before a message that would
take the split's message bytes past ``max_bag_size`` or its time span (log time) past
``max_bag_duration``, the split is handed to a background closer thread and the message opens the
next one. Every message goes to exactly one split. Each split is readable on its own: every
topic is registered in it, the file metadata records (the run's parameters) are repeated, and so
is the last message of each *latched* (transient-local) publication, logged at the time of the
split's first message and counted as one of its messages.

``metadata.yaml`` is written when the bag opens (no files yet), rewritten by the closer each time
a split is finished, and at :meth:`BagRecorder.close`; it lists finished splits only, so a run
killed at any point leaves a directory that ``rosbags`` and ``ros2 bag`` open up to its last
finished split. The split that was open is readable up to its last closed chunk by
:func:`~particle_sim.recording.mcap_reader.iter_messages` (``particle-sim replay DIR`` reads it).

Disk budget: with ``max_disk`` > 0 (bytes of message payload in the directory), a message that
would pass it either ends recording (``disk_policy='stop'``: the open split is finished, later
messages are dropped) or deletes the oldest finished splits until it fits (``'delete_oldest'``,
a ring buffer; an open split that alone fills the budget is finished first, so it goes next).
Each such action is reported in :attr:`notices`.
Failures are those of ``McapRecorder`` (:class:`RecordingError`, raised once).
"""

from __future__ import annotations

import os
import queue
import threading
from dataclasses import dataclass
from pathlib import Path

from .bag_metadata import FileStats, TopicInfo, bag_metadata, write_metadata
from .mcap_writer import McapRecorder, RecordingError, qos_profile_yaml
from .schemas import type_hash

__all__ = ["DISK_POLICIES", "BagRecorder"]

DISK_POLICIES = ("delete_oldest", "stop")


@dataclass
class _Split:
    stats: FileStats  # the caller's view, for the split decisions; metadata.yaml has
    recorder: McapRecorder | None  # recorder.written: what the file holds, even if a write was
    written: FileStats  # interrupted (SIGINT's KeyboardInterrupt) between file and stats
    payload_bytes: int = 0
    finished: bool = False  # closed by the closer thread and listed in metadata.yaml


class BagRecorder:
    """Writes a rosbag2 bag directory ``path`` (created; refused if it holds files).

    ``max_bag_size`` in bytes of message payload per split, ``max_bag_duration`` in seconds of
    log time per split, ``max_disk`` in bytes of payload in the directory (0 = no limit for
    each). ``metadata``, ``chunk_size``, ``compression`` and ``gate`` are passed to every split's
    :class:`McapRecorder`. Both are a ``session.Recorder`` (``add_topic``, ``write``,
    ``close``, ``failed``, ``notices``, ``stats``); this one also repeats ``latched`` messages
    in every split and reports deleted splits and a stop in ``notices``.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        max_bag_size: int = 0,
        max_bag_duration: float = 0.0,
        max_disk: int = 0,
        disk_policy: str = "delete_oldest",
        metadata: dict[str, dict[str, str]] | None = None,
        chunk_size: int = 1 << 20,
        compression: str = "zstd",
        gate: threading.Event | None = None,
    ) -> None:
        if disk_policy not in DISK_POLICIES:
            raise ValueError(f"disk_policy must be one of {DISK_POLICIES}: {disk_policy!r}")
        if min(max_bag_size, max_bag_duration, max_disk) < 0:
            raise ValueError("max_bag_size, max_bag_duration and max_disk must be >= 0")
        self.path = Path(path)
        self.name = self.path.resolve().name
        self.max_bag_size = int(max_bag_size)
        self.max_bag_duration_ns = int(round(max_bag_duration * 1e9))
        self.max_disk = int(max_disk)
        self.disk_policy = disk_policy
        self.error: RecordingError | None = None
        self.notices: list[dict[str, object]] = []  # deleted splits, a stop: for the caller
        self.stopped = False
        self.deleted_splits = 0
        self._error_raised = False
        self._closed = False
        self._metadata = metadata or {}
        self._options = {"chunk_size": chunk_size, "compression": compression, "gate": gate}
        self._topics: dict[str, TopicInfo] = {}
        self._latched: dict[str, bytes] = {}  # topic -> last latched message
        self._splits: list[_Split] = []  # not deleted, oldest first; the last one is open
        self._stored_bytes = 0  # payload bytes in self._splits
        self._next_index = 0
        self._lock = threading.RLock()
        self._closer: queue.SimpleQueue[_Split | Path | None] = queue.SimpleQueue()
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            if any(self.path.iterdir()):
                raise RecordingError(self.path, "bag directory exists and is not empty")
            self._write_metadata()
        except OSError as exc:
            if isinstance(exc, RecordingError):
                raise
            raise RecordingError(self.path, exc.strerror or str(exc)) from exc
        self._open_split()
        self._closer_thread = threading.Thread(target=self._run_closer, name="bag-closer",
                                               daemon=True)
        self._closer_thread.start()

    @property
    def failed(self) -> bool:
        """True after an I/O error: the finished splits stay readable."""
        return self.error is not None

    @property
    def splits(self) -> list[Path]:
        """The split files in the directory now (not deleted), oldest first."""
        with self._lock:
            return [self.path / s.stats.path for s in self._splits]

    def stats(self) -> dict[str, int]:
        """Figures for /diagnostics: splits in the directory now, splits deleted for
        ``max_disk``."""
        return {"bag_splits": len(self.splits), "bag_deleted_splits": self.deleted_splits}

    def add_topic(self, topic: str, type_name: str, qos: str | None = None) -> int:
        """Register ``topic`` (as :meth:`McapRecorder.add_topic`) in this and every later split."""
        qos = qos or qos_profile_yaml()
        with self._lock:
            channel = self._splits[-1].recorder.add_topic(topic, type_name, qos)
            self._topics.setdefault(topic, TopicInfo(topic, type_name, qos,
                                                     type_hash(type_name) or ""))
            return channel

    def write(
        self,
        topic: str,
        data: bytes,
        log_time_ns: int,
        publish_time_ns: int | None = None,
        *,
        latched: bool = False,
    ) -> None:
        """Write one CDR message to the open split, splitting first if it would pass a limit.

        ``latched``: the message is also repeated at the head of every later split (the last
        one per topic). Raises ValueError for an unregistered topic, RecordingError once
        after an I/O error.
        """
        if self._closed or self.stopped or self._check_error():
            return
        data = bytes(data)
        with self._lock:
            if topic not in self._topics:
                raise ValueError(f"topic {topic!r} not registered: call add_topic() first")
            if self.max_disk and self._stored_bytes + len(data) > self.max_disk:
                if not self._make_room(len(data)):
                    return
            split = self._splits[-1]
            if split.stats.message_count and self._split_is_full(split, len(data), log_time_ns):
                split = self._roll(log_time_ns, skip=topic)
            self._write_to(split, topic, data, log_time_ns, publish_time_ns)
            if latched:
                self._latched[topic] = data

    def write_message(self, topic: str, msg: object, log_time_ns: int) -> None:
        """Serialise an rclpy message and :meth:`write` it."""
        from rclpy.serialization import serialize_message

        self.write(topic, serialize_message(msg), log_time_ns)

    def close(self) -> None:
        """Finish the open split, wait for the closer, write the final ``metadata.yaml``.

        Idempotent. Raises RecordingError if a write failed and that error was not raised yet.
        """
        with self._lock:
            if not self._closed:
                self._closed = True
                if not self.stopped:
                    self._closer.put(self._splits[-1])
                self._closer.put(None)
        self._closer_thread.join()
        self._check_error()

    def __enter__(self) -> BagRecorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- caller side (under _lock) --------------------------------------------------------------

    def _split_is_full(self, split: _Split, nbytes: int, log_time_ns: int) -> bool:
        too_big = self.max_bag_size and split.payload_bytes + nbytes > self.max_bag_size
        first = split.stats.first_ns
        too_long = (self.max_bag_duration_ns and first is not None
                    and log_time_ns - first >= self.max_bag_duration_ns)
        return bool(too_big or too_long)

    def _make_room(self, nbytes: int) -> bool:
        """Apply the disk policy before a message of ``nbytes``; False if it is dropped."""
        if self.disk_policy == "stop":
            self.stopped = True
            self._closer.put(self._splits[-1])
            self.notices.append({"type": "recording_stopped", "path": str(self.path),
                                 "reason": f"record.max_disk ({self.max_disk} bytes) reached"})
            return False
        if len(self._splits) == 1 and self._splits[-1].stats.message_count:
            self._roll(None)  # the open split alone fills the budget: it becomes the oldest
        while len(self._splits) > 1 and self._stored_bytes + nbytes > self.max_disk:
            oldest = self._splits.pop(0)
            self._stored_bytes -= oldest.payload_bytes
            self.deleted_splits += 1
            self._closer.put(self.path / oldest.stats.path)
            self.notices.append({"type": "bag_split_deleted", "path": oldest.stats.path,
                                 "messages": oldest.stats.message_count,
                                 "reason": f"record.max_disk ({self.max_disk} bytes)"})
        return True

    def _roll(self, log_time_ns: int | None, skip: str | None = None) -> _Split:
        """Hand the open split to the closer and open the next, with the latched messages but
        ``skip``'s (the topic about to be written) logged at ``log_time_ns``, or when the next
        message comes if None."""
        self._closer.put(self._splits[-1])
        split = self._open_split()
        if log_time_ns is not None:
            for topic, data in self._latched.items():
                if topic != skip:
                    self._write_to(split, topic, data, log_time_ns, None)
        return split

    def _open_split(self) -> _Split:
        stats = FileStats(f"{self.name}_{self._next_index}.mcap")
        self._next_index += 1
        recorder = McapRecorder(self.path / stats.path, metadata=self._metadata,
                                **self._options)
        for t in self._topics.values():
            recorder.add_topic(t.name, t.type, t.qos)
        split = _Split(stats, recorder, recorder.written)
        self._splits.append(split)
        return split

    def _write_to(self, split: _Split, topic: str, data: bytes, log_time_ns: int,
                  publish_time_ns: int | None) -> None:
        if split.stats.first_ns is None and self._latched and topic not in self._latched:
            pending = [t for t in self._latched if t not in split.stats.counts]
            for t in pending:  # a split opened by the disk policy gets them now
                self._write_to(split, t, self._latched[t], log_time_ns, None)
        try:
            split.recorder.write(topic, data, log_time_ns, publish_time_ns)
        except RecordingError as exc:
            self._fail(exc)
            raise
        split.payload_bytes += len(data)
        self._stored_bytes += len(data)
        split.stats.add(topic, int(log_time_ns))

    def _check_error(self) -> bool:
        if self.error is None:
            return False
        if not self._error_raised:
            self._error_raised = True
            raise self.error
        return True

    def _fail(self, exc: RecordingError) -> None:
        if self.error is None:
            self.error = exc
            self._error_raised = True  # the caller raises it now

    # -- closer thread: finishes splits, deletes old ones, rewrites metadata.yaml ---------------

    def _run_closer(self) -> None:
        while (item := self._closer.get()) is not None:
            try:
                if isinstance(item, Path):
                    item.unlink(missing_ok=True)
                elif item.recorder is not None:  # not finished already
                    item.recorder.close()
                    item.recorder, item.finished = None, True  # only its counts are kept
                self._write_metadata()
            except OSError as exc:  # RecordingError from close, or the metadata write
                with self._lock:
                    if self.error is None:
                        self.error = (exc if isinstance(exc, RecordingError)
                                      else RecordingError(self.path, str(exc)))

    def _write_metadata(self) -> None:
        with self._lock:
            files = [s.written for s in self._splits if s.finished]
            topics = list(self._topics.values())
            tree = bag_metadata(topics, files)
        write_metadata(self.path, tree)

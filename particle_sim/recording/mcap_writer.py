"""rosbag2-compatible MCAP writer (profile ``ros2``, ``ros2msg`` schemas, ``cdr`` messages).

Threading: :meth:`McapRecorder.write` only queues the bytes; a background thread owns the
``mcap`` writer, so compression (zstd, ~10 ms for a 100 000-particle cloud) and disk I/O stay off
the caller's tick. The queue holds at most ``MAX_QUEUED_BYTES``; past that, ``write`` waits. A
``gate`` (a ``threading.Event``) holds the thread while it is clear, up to ``GATE_HOLD_S``, before
it writes what is queued: the node clears it through its tick and its engine's advance, so that
the copies and the compression take neither the engine's two cores nor the tick's GIL.

Kill safety: messages are grouped into compressed chunks. A chunk is closed when its uncompressed
size reaches ``chunk_size`` bytes, and the file is then flushed to the operating system, so a
process killed with SIGKILL leaves every message up to the last closed chunk readable (by
:func:`particle_sim.recording.mcap_reader.iter_messages`, ``rerun mcap convert --recover``, or any
non-seeking MCAP reader). Only :meth:`McapRecorder.close` writes the summary and index; call it
from a ``finally`` block or a SIGTERM/SIGINT handler (it is safe there).

Failures: opening raises :class:`RecordingError` (unwritable path, directory, disk full). An I/O
error while writing (disk full, quota) is raised as :class:`RecordingError` once, by the next
``write``, ``add_metadata`` or ``close`` call; the recorder is then *failed*: ``error`` holds the
exception, further writes drop their message without raising, and the file stays readable up to
its last closed chunk. Writes after ``close()`` are dropped too.
"""

from __future__ import annotations

import functools
import os
import queue
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from .bag_metadata import FileStats
from .schemas import message_definition, type_hash

__all__ = ["MAX_QUEUED_BYTES", "McapRecorder", "RecordingError", "qos_profile_yaml"]

MAX_QUEUED_BYTES = 256 << 20
GATE_HOLD_S = 0.05  # the longest the writer waits for its gate before it writes anyway
_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}


class RecordingError(OSError):
    """A recording file could not be opened or written: ``path`` and ``reason``."""

    def __init__(self, path: str | os.PathLike[str], reason: str) -> None:
        super().__init__(f"recording {os.fspath(path)!r}: {reason}")
        self.path = os.fspath(path)
        self.reason = reason


def qos_profile_yaml(
    *,
    reliability: str = "reliable",
    durability: str = "volatile",
    history: str = "keep_last",
    depth: int = 10,
) -> str:
    """``offered_qos_profiles`` channel metadata: one profile in rosbag2's YAML (metadata v9+).

    Values are rosbag2's lower-case policy names (``reliable``/``best_effort``,
    ``volatile``/``transient_local``, ``keep_last``/``keep_all``); durations are left at the
    RMW default (0 s).
    """
    zero = "{sec: 0, nsec: 0}"
    return (
        f"- history: {history}\n  depth: {depth}\n  reliability: {reliability}\n"
        f"  durability: {durability}\n  deadline: {zero}\n  lifespan: {zero}\n"
        f"  liveliness: automatic\n  liveliness_lease_duration: {zero}\n"
        "  avoid_ros_namespace_conventions: false"
    )


class McapRecorder:
    """Writes one MCAP file; use as a context manager or call :meth:`close`. Thread safe.

    ``metadata`` (name -> {key: value}) is written and flushed at once, so it survives a killed
    writer. ``compression`` is ``'zstd'``, ``'lz4'`` or ``'none'``; ``chunk_size`` in bytes.
    ``written`` counts the messages handed to the file (per topic, first and last log time) as
    the writer thread writes them: final after :meth:`close`. ``gate``: the module docstring.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        metadata: dict[str, dict[str, str]] | None = None,
        chunk_size: int = 1 << 20,
        compression: str = "zstd",
        gate: threading.Event | None = None,
    ) -> None:
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {sorted(_COMPRESSION)}: {compression!r}")
        self.path = Path(path)
        self.error: RecordingError | None = None
        self.notices: list[dict[str, object]] = []  # a single file has none (Recorder protocol)
        self._error_raised = False
        self._closed = False
        self._gate = gate
        self._channels: dict[str, tuple[int, str]] = {}
        self._schemas: dict[str, int] = {}
        self._sequence: dict[int, int] = {}
        # SimpleQueue.put is reentrant: close() may run in a signal handler that interrupted put.
        self._queue: queue.SimpleQueue[tuple[Callable[[], None], int] | None] = queue.SimpleQueue()
        self._put_lock = threading.Lock()
        self._bytes_in = 0  # written only under _put_lock
        self._bytes_out = 0  # written only by the worker
        self._topics: dict[int, str] = {}  # channel id -> topic, the worker's
        self.written = FileStats(self.path.name)  # messages in the file: the worker counts them
        try:
            self._file = open(self.path, "wb")
        except OSError as exc:
            raise RecordingError(self.path, exc.strerror or str(exc)) from exc
        self._writer = Writer(
            self._file, chunk_size=chunk_size, compression=_COMPRESSION[compression]
        )
        try:
            self._writer.start(profile="ros2", library="particle_sim")
            for name, data in (metadata or {}).items():
                self._writer.add_metadata(name, data)
            self._file.flush()
        except OSError as exc:
            self._fail(exc)
            self._error_raised = True
            raise self.error from exc
        self._worker = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._worker.start()

    @property
    def failed(self) -> bool:
        """True after an I/O error: the file is readable up to its last closed chunk."""
        return self.error is not None

    def stats(self) -> dict[str, int]:
        """Figures for /diagnostics beyond on/off: none for a single file."""
        return {}

    def add_topic(self, topic: str, type_name: str, qos: str | None = None) -> int:
        """Register ``topic`` of ROS type ``type_name`` (e.g. ``'std_msgs/msg/String'``).

        ``qos`` is the ``offered_qos_profiles`` YAML (default :func:`qos_profile_yaml`).
        Returns the channel id; registering the same topic and type again returns it again.
        Raises SchemaError if the type's definition is not installed.
        """
        with self._put_lock:
            if topic in self._channels:
                channel_id, known = self._channels[topic]
                if known != type_name:
                    raise ValueError(f"topic {topic!r} is recorded as {known}, not {type_name}")
                return channel_id
            if self._closed:
                raise RecordingError(self.path, "recorder is closed")
            schema_id = self._schemas.get(type_name)
            if schema_id is None:
                text = message_definition(type_name).encode()
                schema_id = self._schemas[type_name] = len(self._schemas) + 1
                self._enqueue(functools.partial(self._register_schema, schema_id, type_name, text))
            channel_metadata = {"offered_qos_profiles": qos or qos_profile_yaml()}
            if (hash_string := type_hash(type_name)) is not None:
                channel_metadata["topic_type_hash"] = hash_string
            channel_id = len(self._channels) + 1
            self._channels[topic] = (channel_id, type_name)
            self._sequence[channel_id] = 0
            self._enqueue(
                functools.partial(
                    self._register_channel, channel_id, topic, schema_id, channel_metadata
                )
            )
            return channel_id

    def write(
        self,
        topic: str,
        data: bytes,
        log_time_ns: int,
        publish_time_ns: int | None = None,
        *,
        latched: bool = False,
    ) -> None:
        """Queue one CDR-serialised message (as from ``rclpy.serialization``) on ``topic``.

        Times in integer nanoseconds (``publish_time_ns`` defaults to ``log_time_ns``).
        ``latched`` is :class:`~.bag_writer.BagRecorder`'s (repeat in every split): one file
        holds the message once either way. Raises ValueError for an unregistered topic,
        RecordingError once after an I/O error.
        """
        if self._closed or self._check_error():
            return
        data = bytes(data)
        log_time = int(log_time_ns)
        publish_time = log_time if publish_time_ns is None else int(publish_time_ns)
        with self._put_lock:
            entry = self._channels.get(topic)
            if entry is None:
                raise ValueError(f"topic {topic!r} not registered: call add_topic() first")
            channel_id = entry[0]
            sequence = self._sequence[channel_id]
            self._sequence[channel_id] = sequence + 1
            add = functools.partial(
                self._add_message, channel_id, log_time, data, publish_time, sequence
            )
            self._enqueue(add, len(data))
        while self._bytes_in - self._bytes_out > MAX_QUEUED_BYTES and self._worker.is_alive():
            time.sleep(0.001)

    def write_message(self, topic: str, msg: Any, log_time_ns: int) -> None:
        """Serialise an rclpy message and :meth:`write` it."""
        from rclpy.serialization import serialize_message

        self.write(topic, serialize_message(msg), log_time_ns)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Write a metadata record (string keys and values), flushed to the OS when written."""
        if self._closed or self._check_error():
            return
        with self._put_lock:
            metadata = {str(k): str(v) for k, v in data.items()}
            self._enqueue(functools.partial(self._add_metadata, name, metadata))

    def close(self) -> None:
        """Write everything queued, the last chunk, summary and index; close the file.

        Idempotent; safe in a signal handler. Raises RecordingError if a write failed and that
        error was not raised yet.
        """
        if not self._closed:
            self._closed = True
            self._queue.put(None)
            self._worker.join()
        self._check_error()

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- caller side ----------------------------------------------------------------------------

    def _enqueue(self, op: Callable[[], None], nbytes: int = 0) -> None:
        """Queue a writer operation (caller holds _put_lock)."""
        self._bytes_in += nbytes
        self._queue.put((op, nbytes))

    def _check_error(self) -> bool:
        """True if failed; raises the error the first time it is seen."""
        if self.error is None:
            return False
        if not self._error_raised:
            self._error_raised = True
            raise self.error
        return True

    # -- worker side: the only code touching self._writer after __init__ --------------------------

    def _run(self) -> None:
        while (item := self._queue.get()) is not None:
            if self._gate is not None:
                self._gate.wait(GATE_HOLD_S)
            while item is not None:  # then everything queued, without waiting again
                self._do(item)
                try:
                    item = self._queue.get_nowait()
                except queue.Empty:
                    break
            else:
                break  # closed while draining
        if self.error is None:
            try:
                self._writer.finish()
                self._file.close()
            except Exception as exc:
                self._fail(exc)

    def _do(self, item: tuple[Callable[[], None], int]) -> None:
        """Run one queued writer operation (none once failed) and count its bytes out."""
        op, nbytes = item
        if self.error is None:
            try:
                op()
            except Exception as exc:  # I/O errors mostly; anything else fails it too
                self._fail(exc)
        self._bytes_out += nbytes

    def _fail(self, exc: Exception) -> None:
        reason = getattr(exc, "strerror", None) or str(exc)
        self.error = RecordingError(self.path, f"write failed: {reason}")
        self.error.__cause__ = exc
        try:
            self._file.close()
        except OSError:
            pass

    def _register_schema(self, schema_id: int, type_name: str, text: bytes) -> None:
        if self._writer.register_schema(type_name, "ros2msg", text) != schema_id:
            raise RuntimeError("mcap writer numbered schemas differently")

    def _register_channel(
        self, channel_id: int, topic: str, schema_id: int, metadata: dict[str, str]
    ) -> None:
        if self._writer.register_channel(topic, "cdr", schema_id, metadata) != channel_id:
            raise RuntimeError("mcap writer numbered channels differently")
        self._topics[channel_id] = topic

    def _add_message(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int
    ) -> None:
        before = self._file.tell()
        self._writer.add_message(channel_id, log_time, data, publish_time, sequence)
        self.written.add(self._topics[channel_id], log_time)
        if self._file.tell() != before:  # the writer closed a chunk: push it to the OS
            self._file.flush()

    def _add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._writer.add_metadata(name, data)
        self._file.flush()

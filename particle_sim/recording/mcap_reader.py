"""Reading MCAP recordings, including ones whose writer was killed.

A complete file (ending in a footer and magic) is read through its index with the ``mcap``
library's seeking reader. A truncated file (no footer: the writer was killed or ran out of disk)
is read front to back with the non-seeking ``StreamReader``, with chunk CRCs checked, stopping
quietly at the first record that is cut off or corrupt: every message up to the last complete
chunk is returned. Messages come in file order (the order they were written).

Every function here also takes a rosbag2 bag directory (``record.bag``): its splits are read
in order, those ``metadata.yaml`` lists and then any it does not list yet (the split that was
open when the writer was killed); the parameters metadata is the first split's.
"""

from __future__ import annotations

import functools
import importlib
import os
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from .bag_metadata import read_bag_files

__all__ = [
    "RecordedMessage",
    "bag_files",
    "decode",
    "is_complete",
    "iter_messages",
    "read_metadata",
]

_MAGIC = b"\x89MCAP0\r\n"
_FOOTER_OPCODE = 0x02
_FOOTER_RECORD = 1 + 8 + 20  # opcode, length, summary_start, summary_offset_start, crc


class RecordedMessage(NamedTuple):
    """One message: topic, ROS type name, log time (ns) and its CDR bytes."""

    topic: str
    type_name: str
    log_time_ns: int
    data: bytes


def bag_files(path: str | os.PathLike[str]) -> list[Path]:
    """The MCAP files of a recording: the file itself, or a bag directory's splits in order.

    Raises ValueError for a directory that is not a bag (no or a malformed metadata.yaml)."""
    path = Path(path)
    if path.is_dir():
        listed, unlisted = read_bag_files(path)
        if not listed + unlisted:
            raise ValueError(f"{path}: the bag directory holds no .mcap files")
        return listed + unlisted
    return [path]


def is_complete(path: str | os.PathLike[str]) -> bool:
    """True if the file ends with an MCAP footer (it was closed), False if it was cut short;
    for a bag directory, if every split was closed and metadata.yaml lists them all."""
    if Path(path).is_dir():
        listed, unlisted = read_bag_files(path)
        return not unlisted and all(map(is_complete, listed))
    with open(path, "rb") as f:
        size = f.seek(0, os.SEEK_END)
        if size < 2 * len(_MAGIC) + _FOOTER_RECORD:
            return False
        f.seek(size - len(_MAGIC) - _FOOTER_RECORD)
        tail = f.read()
    return tail.endswith(_MAGIC) and tail[0] == _FOOTER_OPCODE


def _stream_records(f: Any) -> Iterator[Any]:
    """Records of a possibly truncated file, up to the first unreadable one."""
    try:
        yield from StreamReader(f, validate_crcs=True).records
    except Exception:  # a cut-off file ends in many ways: EndOfFile, zstd or CRC errors
        return


def iter_messages(
    path: str | os.PathLike[str], topics: Iterable[str] | None = None
) -> Iterator[RecordedMessage]:
    """Messages of an MCAP file or bag directory (optionally only ``topics``), tolerating a
    truncated file."""
    wanted = None if topics is None else set(topics)
    for file in bag_files(path):
        yield from _file_messages(file, wanted)


def _file_messages(path: Path, wanted: set[str] | None) -> Iterator[RecordedMessage]:
    complete = is_complete(path)
    with open(path, "rb") as f:
        if complete:
            for schema, channel, message in make_reader(f).iter_messages(
                topics=wanted, log_time_order=False
            ):
                yield RecordedMessage(
                    channel.topic, schema.name if schema else "", message.log_time, message.data
                )
            return
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        for record in _stream_records(f):
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                channel = channels[record.channel_id]
                if wanted is None or channel.topic in wanted:
                    schema = schemas.get(channel.schema_id)
                    yield RecordedMessage(
                        channel.topic, schema.name if schema else "", record.log_time, record.data
                    )


def read_metadata(path: str | os.PathLike[str]) -> dict[str, dict[str, str]]:
    """Metadata records, name -> {key: value} (a later record of the same name wins)."""
    path = bag_files(path)[0]
    with open(path, "rb") as f:
        if is_complete(path):
            records: Iterable[Any] = make_reader(f).iter_metadata()
        else:
            records = (r for r in _stream_records(f) if isinstance(r, Metadata))
        return {r.name: dict(r.metadata) for r in records}


@functools.cache
def _message_class(type_name: str) -> type:
    try:
        from rosidl_runtime_py.utilities import get_message
    except ImportError:
        package, _, name = type_name.split("/")
        return getattr(importlib.import_module(f"{package}.msg"), name)
    return get_message(type_name)


def decode(type_name: str, data: bytes) -> Any:
    """Deserialise CDR bytes into the rclpy message of ``type_name`` (``'pkg/msg/Type'``)."""
    from rclpy.serialization import deserialize_message

    return deserialize_message(data, _message_class(type_name))

"""rosbag2's ``metadata.yaml`` (version 9, as ``rosbag2_storage``'s ``yaml.hpp`` writes it).

A bag directory holds ``metadata.yaml`` beside its storage files; ``ros2 bag info|play`` and
``rosbags.rosbag2.Reader`` open the directory through it. Times are integer nanoseconds (log
time, since the epoch); a file's and the bag's ``duration`` is last minus first message time.
The file is written atomically (a temporary file renamed over it), so a reader or a killed run
sees either the previous or the new version, never half of one.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

__all__ = [
    "METADATA_FILE",
    "METADATA_VERSION",
    "ROS_DISTRO",
    "FileStats",
    "TopicInfo",
    "bag_metadata",
    "read_bag_files",
    "write_metadata",
]

METADATA_FILE = "metadata.yaml"
METADATA_VERSION = 9  # rosbag2 Jazzy/Kilted; v9 stores offered_qos_profiles as a YAML list
ROS_DISTRO = "kilted"  # the distribution of the pinned ros-* wheels (requirements.txt)


@dataclass
class TopicInfo:
    """A recorded topic: ROS type, ``offered_qos_profiles`` (rosbag2 YAML text), type hash."""

    name: str
    type: str
    qos: str
    type_hash: str = ""


@dataclass
class FileStats:
    """Messages in one storage file: count per topic and first/last log time (ns)."""

    path: str  # relative to the bag directory
    counts: dict[str, int] = field(default_factory=dict)
    first_ns: int | None = None
    last_ns: int = 0

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    def add(self, topic: str, log_time_ns: int) -> None:
        """Count one message on ``topic`` logged at ``log_time_ns``."""
        self.counts[topic] = self.counts.get(topic, 0) + 1
        if self.first_ns is None or log_time_ns < self.first_ns:
            self.first_ns = log_time_ns
        self.last_ns = max(self.last_ns, log_time_ns)


def _time_span(first: int | None, last: int) -> tuple[dict[str, int], dict[str, int]]:
    start = first or 0
    return ({"nanoseconds_since_epoch": start},
            {"nanoseconds": last - start if first is not None else 0})


def bag_metadata(
    topics: list[TopicInfo], files: list[FileStats], custom_data: dict[str, str] | None = None
) -> dict[str, Any]:
    """The ``metadata.yaml`` tree of a bag of MCAP ``files`` (in order) recording ``topics``."""
    firsts = [f.first_ns for f in files if f.first_ns is not None]
    first = min(firsts) if firsts else None
    last = max((f.last_ns for f in files if f.first_ns is not None), default=0)
    starting, duration = _time_span(first, last)
    file_entries = []
    for f in files:
        f_start, f_duration = _time_span(f.first_ns, f.last_ns)
        file_entries.append({"path": f.path, "starting_time": f_start, "duration": f_duration,
                             "message_count": f.message_count})
    return {"rosbag2_bagfile_information": {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": duration,
        "starting_time": starting,
        "message_count": sum(f.message_count for f in files),
        "topics_with_message_count": [
            {"topic_metadata": {"name": t.name, "type": t.type, "serialization_format": "cdr",
                                "offered_qos_profiles": yaml.safe_load(t.qos) or [],
                                "type_description_hash": t.type_hash},
             "message_count": sum(f.counts.get(t.name, 0) for f in files)}
            for t in topics],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f.path for f in files],
        "files": file_entries,
        "custom_data": dict(custom_data or {}),
        "ros_distro": ROS_DISTRO,
    }}


def write_metadata(directory: str | os.PathLike[str], metadata: dict[str, Any]) -> None:
    """Write ``directory/metadata.yaml`` atomically (temporary file, fsync, rename)."""
    target = Path(directory) / METADATA_FILE
    tmp = target.with_name(f".{METADATA_FILE}.tmp")
    with open(tmp, "w") as f:
        yaml.safe_dump(metadata, f, sort_keys=False)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, target)


def read_bag_files(directory: str | os.PathLike[str]) -> tuple[list[Path], list[Path]]:
    """The storage files of a bag directory: those ``metadata.yaml`` lists, in order, and the
    ``.mcap`` files beside them it does not list (a split that was still open when the writer
    was killed), sorted by their split number.

    Raises ValueError naming the problem if ``metadata.yaml`` is missing or malformed.
    """
    directory = Path(directory)
    path = directory / METADATA_FILE
    try:
        info = yaml.safe_load(path.read_text())["rosbag2_bagfile_information"]
        listed = [directory / Path(p).name for p in info["relative_file_paths"]]
    except FileNotFoundError:
        raise ValueError(f"{directory}: not a bag directory (no {METADATA_FILE})") from None
    except (yaml.YAMLError, KeyError, TypeError) as exc:
        raise ValueError(f"{path}: not a rosbag2 metadata file ({exc})") from None
    if missing := [p.name for p in listed if not p.exists()]:
        raise ValueError(f"{path}: listed files missing: {', '.join(missing)}")

    def split_number(p: Path) -> tuple[int, str]:
        tail = p.stem.rpartition("_")[2]
        return (int(tail) if tail.isdigit() else -1, p.name)

    unlisted = sorted(set(directory.glob("*.mcap")) - set(listed), key=split_number)
    return listed, unlisted

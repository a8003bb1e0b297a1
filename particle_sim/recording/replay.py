"""Replay of a run's bag: its summary, and republishing it on ROS topics at the recorded pace.

``republish`` is for machines without rosbag2 (``ros2 bag play``): every recorded message goes out
as its recorded CDR bytes (rclpy publishes bytes as a serialised message) on its topic and type,
in file order, each at ``(log_time - first log_time) / rate`` after the start. QoS per topic comes
from the channel's ``offered_qos_profiles``: transient local (latched) if any recorded publisher
offered it, best effort only if all did, the largest depth. Log times are what the recorder
stamped: the wall clock for the node, simulation time for ``particle-sim run``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import yaml
from mcap.reader import make_reader
from mcap.records import Channel, Schema

from .mcap_reader import (
    _MAGIC,
    _message_class,
    _stream_records,
    bag_files,
    is_complete,
    iter_messages,
)

__all__ = ["BagError", "ChannelInfo", "check_bag", "read_channels", "republish", "summarise"]


class BagError(ValueError):
    """The file is missing, not an MCAP, or not a particle_sim run."""


@dataclass
class ChannelInfo:
    """One recorded topic: ROS type, QoS YAML, and (from :func:`summarise`) counts and times."""

    topic: str
    type_name: str
    qos_yaml: str = ""
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    nbytes: int = 0


@dataclass
class BagSummary:
    """Channels by topic, and the overall log-time span (ns)."""

    channels: dict[str, ChannelInfo] = field(default_factory=dict)
    complete: bool = True

    @property
    def messages(self) -> int:
        return sum(c.count for c in self.channels.values())

    @property
    def span_ns(self) -> tuple[int, int] | None:
        firsts = [c.first_ns for c in self.channels.values() if c.first_ns is not None]
        lasts = [c.last_ns for c in self.channels.values() if c.last_ns is not None]
        return (min(firsts), max(lasts)) if firsts else None


def check_bag(path: str | os.PathLike[str], particles_topic: str) -> dict[str, ChannelInfo]:
    """The channels of a readable particle_sim bag (an MCAP file or a bag directory); raises
    BagError naming what is wrong."""
    try:
        files = bag_files(path)
    except ValueError as exc:
        raise BagError(str(exc)) from exc
    for file in files:
        try:
            with open(file, "rb") as f:
                head = f.read(len(_MAGIC))
        except OSError as exc:
            raise BagError(f"{os.fspath(file)}: {exc.strerror or exc}") from exc
        if head != _MAGIC:
            raise BagError(f"{os.fspath(file)}: not an MCAP file")
    channels = read_channels(path)
    if particles_topic not in channels:
        raise BagError(f"{os.fspath(path)}: no {particles_topic} topic (topics: "
                       f"{', '.join(sorted(channels)) or 'none'})")
    return channels


def read_channels(path: str | os.PathLike[str]) -> dict[str, ChannelInfo]:
    """Topic -> ChannelInfo (type and QoS) of every channel, from a complete or cut-off bag;
    of a bag directory, over its splits (the first that has a topic describes it)."""
    channels: dict[str, ChannelInfo] = {}
    for file in reversed(bag_files(path)):
        channels.update(_file_channels(file))
    return channels


def _file_channels(path: os.PathLike[str]) -> dict[str, ChannelInfo]:
    schemas: dict[int, str] = {}
    channels: list[Channel] = []
    with open(path, "rb") as f:
        if is_complete(path):
            summary = make_reader(f).get_summary()
            if summary is not None:
                schemas = {i: s.name for i, s in summary.schemas.items()}
                channels = list(summary.channels.values())
        if not channels:
            f.seek(0)
            for record in _stream_records(f):
                if isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel):
                    channels.append(record)
    return {
        c.topic: ChannelInfo(c.topic, schemas.get(c.schema_id, ""),
                             c.metadata.get("offered_qos_profiles", ""))
        for c in channels
    }


def summarise(path: str | os.PathLike[str], channels: dict[str, ChannelInfo]) -> BagSummary:
    """Message counts, bytes and log-time spans per topic (reads the whole bag)."""
    summary = BagSummary(channels=channels, complete=is_complete(path))
    for topic, type_name, log_time, data in iter_messages(path):
        info = channels.setdefault(topic, ChannelInfo(topic, type_name))
        info.count += 1
        info.nbytes += len(data)
        info.first_ns = log_time if info.first_ns is None else min(info.first_ns, log_time)
        info.last_ns = log_time if info.last_ns is None else max(info.last_ns, log_time)
    return summary


def _qos(qos_yaml: str):
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    try:
        profiles = yaml.safe_load(qos_yaml) or []
    except yaml.YAMLError:
        profiles = []
    profiles = [p for p in profiles if isinstance(p, dict)] if isinstance(profiles, list) else []
    latched = any(p.get("durability") == "transient_local" for p in profiles)
    best_effort = bool(profiles) and all(p.get("reliability") == "best_effort" for p in profiles)
    depth = max([int(p.get("depth") or 0) for p in profiles] + [10 if not latched else 1])
    return QoSProfile(
        depth=depth,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def republish(
    path: str | os.PathLike[str],
    channels: dict[str, ChannelInfo],
    *,
    rate: float = 1.0,
    wait_for: str | None = None,
    wait_s: float = 0.0,
    progress: Callable[[int], None] | None = None,
) -> int:
    """Publish every message of the bag at the recorded pace / ``rate``; returns the count.

    Before the first message, waits up to ``wait_s`` seconds for a subscriber on ``wait_for``
    (discovery takes a moment; volatile messages sent before it are lost). Owns rclpy's init
    and shutdown; Ctrl-C stops it early.
    """
    if not rate > 0:
        raise ValueError(f"rate must be > 0: {rate!r}")
    import rclpy
    from rclpy.duration import Duration
    from rclpy.node import Node

    rclpy.init()
    node = Node("particle_sim_replay")
    sent = 0
    try:
        publishers = {
            topic: node.create_publisher(
                _message_class(info.type_name), topic, _qos(info.qos_yaml))
            for topic, info in channels.items()
            if info.type_name
        }
        deadline = time.monotonic() + wait_s
        if wait_for in publishers:
            while publishers[wait_for].get_subscription_count() == 0 and (
                time.monotonic() < deadline
            ):
                time.sleep(0.01)
        start = time.monotonic()
        first_ns = None
        for topic, _, log_time, data in iter_messages(path, publishers):
            first_ns = log_time if first_ns is None else first_ns
            delay = start + (log_time - first_ns) * 1e-9 / rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            publishers[topic].publish(data)
            sent += 1
            if progress is not None:
                progress(sent)
        for publisher in publishers.values():  # reliable: let the last messages arrive
            publisher.wait_for_all_acked(Duration(seconds=1.0))
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return sent

"""rosbag2 bag directories (BagRecorder): splits by size and duration, the latched outline and
the parameters in every split, metadata.yaml read back by rosbags (the oracle), a killed writer,
the disk budget, and bad input."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
from collections import Counter
from pathlib import Path

import pytest
import yaml
from rclpy.serialization import serialize_message
from rosbags.rosbag2 import Reader
from std_msgs.msg import String
from test_recording_mcap import CLOUD_TYPE, EVENTS, MARKERS, PARAMETERS, PARTICLES, make_cloud

from particle_sim.recording.bag_metadata import read_bag_files
from particle_sim.recording.bag_writer import BagRecorder
from particle_sim.recording.mcap_reader import iter_messages, read_metadata
from particle_sim.recording.mcap_writer import RecordingError, qos_profile_yaml

LATCHED_QOS = qos_profile_yaml(durability="transient_local", depth=1)
MARKER_TYPE, STRING_TYPE = "visualization_msgs/msg/MarkerArray", "std_msgs/msg/String"


def _outline() -> bytes:
    from visualization_msgs.msg import Marker, MarkerArray

    return serialize_message(MarkerArray(markers=[Marker(ns="chamber", id=1)]))


# Serialised once: rclpy's CDR leaves alignment padding unset (byte 21, after the empty
# frame_id, holds whatever the buffer held), so two serialisations of one message may differ
# (seen under load); the bag must repeat the bytes it was given, so the tests compare with those.
OUTLINE = _outline()


def event(i: int) -> bytes:
    return serialize_message(String(data=f'{{"type": "injected", "n": {i}}}'))


def open_bag(path: Path, **kw) -> BagRecorder:
    bag = BagRecorder(path, metadata={"particle_sim.parameters": PARAMETERS}, **kw)
    bag.add_topic(PARTICLES, CLOUD_TYPE)
    bag.add_topic(EVENTS, STRING_TYPE, qos_profile_yaml(depth=1000))
    bag.add_topic(MARKERS, MARKER_TYPE, LATCHED_QOS)
    return bag


def record_run(bag: BagRecorder, frames: int, width: int = 2000) -> Counter:
    """The outline once (latched), then `frames` clouds at 30 Hz log time and an event each;
    returns the messages written per topic."""
    t0 = 1_700_000_000_000_000_000
    bag.write(MARKERS, OUTLINE, t0, latched=True)
    for i in range(frames):
        t = t0 + i * 33_333_333
        bag.write(PARTICLES, serialize_message(make_cloud(width, i / 30, seed=i)), t)
        bag.write(EVENTS, event(i), t)
    return Counter({MARKERS: 1, PARTICLES: frames, EVENTS: frames})


def read_dir(path: Path) -> tuple[dict, list[tuple[str, int, bytes]]]:
    """rosbags' reading of a bag directory: {topic: offered QoS}, [(topic, log time, raw)]."""
    with Reader(path) as reader:
        messages = [(c.topic, t, raw) for c, t, raw in reader.messages()]
        return {c.topic: c.ext.offered_qos_profiles for c in reader.connections}, messages


def test_split_by_size_reads_back_once_in_rosbags(tmp_path):
    bag_dir = tmp_path / "run"
    bag = open_bag(bag_dir, max_bag_size=300_000, compression="lz4")
    written = record_run(bag, 60)  # 64 kB a cloud: ~4 clouds a split
    bag.close()
    splits = bag.splits
    assert sorted(splits) == sorted(bag_dir.glob("*.mcap")) and len(splits) >= 10
    assert [p.name for p in bag.splits] == [f"run_{i}.mcap" for i in range(len(splits))]
    meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    assert meta["relative_file_paths"] == [p.name for p in bag.splits]

    qos, messages = read_dir(bag_dir)
    counts = Counter(topic for topic, _, _ in messages)
    # The latched outline heads every split; every other message is there once.
    assert counts == written + Counter({MARKERS: len(splits) - 1})
    assert len(messages) == meta["message_count"] == sum(f["message_count"]
                                                         for f in meta["files"])
    by_topic = {t["topic_metadata"]["name"]: t["message_count"]
                for t in meta["topics_with_message_count"]}
    assert by_topic == dict(counts)
    clouds = [(t, raw) for topic, t, raw in messages if topic == PARTICLES]
    assert len({raw for _, raw in clouds}) == len(clouds) == 60
    assert [t for t, _ in clouds] == sorted(t for t, _ in clouds)
    assert qos[MARKERS][0].durability.name == "TRANSIENT_LOCAL" and qos[EVENTS][0].depth == 1000
    for split, info in zip(splits, meta["files"], strict=True):
        assert split.stat().st_size <= 300_000 + 50_000  # payload cap plus schemas and index
        alone = list(iter_messages(split))  # each split stands alone: outline and parameters
        assert alone[0].topic == MARKERS and alone[0].data == OUTLINE
        assert read_metadata(split)["particle_sim.parameters"] == PARAMETERS
        assert len(alone) == info["message_count"]
        assert info["starting_time"]["nanoseconds_since_epoch"] == alone[0].log_time_ns


def test_split_by_duration(tmp_path):
    bag = open_bag(tmp_path / "timed", max_bag_duration=0.5)
    record_run(bag, 60, width=10)  # 2 s of log time
    bag.close()
    meta = yaml.safe_load((tmp_path / "timed" / "metadata.yaml").read_text())
    files = meta["rosbag2_bagfile_information"]["files"]
    assert len(files) == 4
    assert all(f["duration"]["nanoseconds"] < 500_000_000 for f in files)
    _, messages = read_dir(tmp_path / "timed")
    assert Counter(t for t, _, _ in messages)[PARTICLES] == 60


def test_metadata_lists_finished_splits_while_running(tmp_path):
    bag = open_bag(tmp_path / "live", max_bag_size=200_000)
    assert Reader(tmp_path / "live")  # valid before the first message
    record_run(bag, 20)
    bag._closer.put(None)  # let the closer finish what it has, then look
    bag._closer_thread.join()
    listed, unlisted = read_bag_files(tmp_path / "live")
    assert [p.name for p in listed] == [p.name for p in bag.splits[:-1]]
    assert [p.name for p in unlisted] == [bag.splits[-1].name]
    with Reader(tmp_path / "live") as reader:
        assert reader.message_count == sum(1 for _ in reader.messages())


def test_killed_writer_leaves_a_readable_directory(tmp_path):
    bag_dir = tmp_path / "killed"
    script = textwrap.dedent(f"""
        import os, signal, sys
        sys.path.insert(0, {str(Path(__file__).parent)!r})
        from test_recording_bag import open_bag, record_run
        bag = open_bag({str(bag_dir)!r}, max_bag_size=300_000, chunk_size=50_000)
        record_run(bag, 40)
        import time; time.sleep(0.5)
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    done = subprocess.run([sys.executable, "-c", script], timeout=60)
    assert done.returncode == -signal.SIGKILL
    listed, unlisted = read_bag_files(bag_dir)
    # the open split, and on a loaded machine finished ones the closer had not listed yet
    assert len(listed) >= 3 and len(unlisted) >= 1
    with Reader(bag_dir) as reader:
        n_listed = sum(1 for _ in reader.messages())
        assert n_listed == reader.message_count > 0
    clouds = sum(1 for split in unlisted  # each up to its last closed chunk
                 for m in iter_messages(split) if m.topic == PARTICLES)
    with Reader(bag_dir) as reader:
        listed_clouds = sum(1 for c, _, _ in reader.messages() if c.topic == PARTICLES)
    assert 35 <= listed_clouds + clouds <= 40


def test_disk_budget_ring_buffer_deletes_oldest(tmp_path):
    bag = open_bag(tmp_path / "ring", max_bag_size=300_000, max_disk=1_000_000)
    record_run(bag, 60)
    bag.close()
    assert bag.deleted_splits > 0
    assert [n["type"] for n in bag.notices] == ["bag_split_deleted"] * bag.deleted_splits
    files = sorted((tmp_path / "ring").glob("*.mcap"))
    assert sum(p.stat().st_size for p in files) <= 1_000_000 + 4 * 50_000
    assert files[0].name != "ring_0.mcap"
    with Reader(tmp_path / "ring") as reader:
        messages = list(reader.messages())
        assert len(messages) == reader.message_count
        last = max(t for c, t, _ in messages if c.topic == PARTICLES)
    assert last == 1_700_000_000_000_000_000 + 59 * 33_333_333  # the newest frames kept


def test_disk_budget_stop(tmp_path):
    bag = open_bag(tmp_path / "stop", max_disk=500_000, disk_policy="stop")
    record_run(bag, 60)
    bag.close()
    assert bag.stopped and bag.notices[0]["type"] == "recording_stopped"
    assert "record.max_disk" in bag.notices[0]["reason"]
    with Reader(tmp_path / "stop") as reader:
        clouds = sum(1 for c, _, _ in reader.messages() if c.topic == PARTICLES)
    assert clouds == 7  # 64 kB each: the eighth would pass 500 kB


def test_refuses_a_directory_with_files_and_bad_arguments(tmp_path):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "old.mcap").write_bytes(b"keep me")
    with pytest.raises(RecordingError, match="not empty"):
        BagRecorder(tmp_path / "full")
    assert (tmp_path / "full" / "old.mcap").read_bytes() == b"keep me"
    (tmp_path / "file").write_text("x")
    with pytest.raises(RecordingError):
        BagRecorder(tmp_path / "file")
    with pytest.raises(ValueError, match="disk_policy"):
        BagRecorder(tmp_path / "p", disk_policy="shred")
    bag = open_bag(tmp_path / "ok")
    with pytest.raises(ValueError, match="not registered"):
        bag.write("/unknown", b"", 0)
    bag.close()


def test_unwritable_parent_is_a_recording_error():
    """/proc refuses a new directory even to root (who ignores permission bits)."""
    with pytest.raises(RecordingError, match="particle_sim_bag"):
        BagRecorder("/proc/particle_sim_bag")


def test_a_latched_message_that_splits_is_written_once(tmp_path):
    cloud = serialize_message(make_cloud(3000, 0.0))
    bag = open_bag(tmp_path / "latched", max_bag_size=len(OUTLINE) + len(cloud))
    t0 = 1_700_000_000_000_000_000
    bag.write(MARKERS, OUTLINE, t0, latched=True)
    bag.write(PARTICLES, cloud, t0 + 1)  # fills split 0
    newer = OUTLINE + b"\0\0\0\0"
    bag.write(MARKERS, newer, t0 + 2, latched=True)  # opens split 1
    bag.write(EVENTS, event(0), t0 + 3)
    bag.write(PARTICLES, cloud, t0 + 4)  # opens split 2
    bag.close()
    splits = [[(m.topic, m.data) for m in iter_messages(p)] for p in bag.splits]
    assert splits[1] == [(MARKERS, newer), (EVENTS, event(0))]
    assert splits[2][0] == (MARKERS, newer) and len(splits[2]) == 2


def test_metadata_counts_what_the_files_hold_after_an_interrupted_write(tmp_path, monkeypatch):
    """SIGINT's KeyboardInterrupt can land between a split's file write and the bag's own
    bookkeeping: metadata.yaml still declares exactly the messages the files hold."""
    bag = open_bag(tmp_path / "interrupted", max_bag_size=200_000)
    record_run(bag, 10)

    def interrupt(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr(bag._splits[-1].stats, "add", interrupt)
    with pytest.raises(KeyboardInterrupt):
        bag.write(EVENTS, event(99), 1_800_000_000_000_000_000)
    bag.close()
    with Reader(tmp_path / "interrupted") as reader:
        assert sum(1 for _ in reader.messages()) == reader.message_count
        assert sum(1 for c, _, _ in reader.messages() if c.topic == EVENTS) == 11

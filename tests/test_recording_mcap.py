"""MCAP recording round trips, checked with independent readers (mcap, mcap_ros2, rosbags,
the rerun CLI), plus kill, signal and I/O-failure behaviour of the writer."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import serialize_message
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import String

from particle_sim.recording.mcap_reader import decode, is_complete, iter_messages, read_metadata
from particle_sim.recording.mcap_writer import McapRecorder, RecordingError, qos_profile_yaml
from particle_sim.recording.schemas import message_definition

REPO = Path(__file__).resolve().parents[1]
RERUN = str(Path(sys.executable).with_name("rerun"))
PARTICLES, EVENTS, MARKERS = (
    "/particle_sim/particles",
    "/particle_sim/events",
    "/particle_sim/markers",
)
CLOUD_TYPE, STRING_TYPE = "sensor_msgs/msg/PointCloud2", "std_msgs/msg/String"
PARAMETERS = {"chamber": "bv", "chamber_radius": "0.1", "length_ratio": "5.0"}
FIELDS = ("x", "y", "z", "vx", "vy", "vz", "diameter")
POINT_DTYPE = np.dtype([(name, "<f4") for name in FIELDS] + [("id", "<u4")])
WIDTHS = (0, 1, 7, 500, 3000)


def make_cloud(n: int, t: float, seed: int = 0, first_id: int = 0) -> PointCloud2:
    """A particles cloud as the node publishes it: 7 float32 fields then a uint32 id."""
    rng = np.random.default_rng(seed)
    points = np.zeros(n, dtype=POINT_DTYPE)
    r, theta = 0.1 * np.sqrt(rng.random(n)), 2 * np.pi * rng.random(n)
    points["x"], points["y"], points["z"] = (
        r * np.cos(theta),
        r * np.sin(theta),
        0.5 * rng.random(n),
    )
    points["vx"], points["vy"], points["vz"] = rng.normal(size=(3, n))
    points["diameter"] = 10 ** rng.uniform(-6, -4, n)
    points["id"] = np.arange(first_id, first_id + n)
    msg = PointCloud2()
    msg.header.frame_id = "chamber"
    msg.header.stamp.sec, msg.header.stamp.nanosec = int(t), round((t % 1) * 1e9)
    msg.height, msg.width = 1, n
    msg.fields = [
        PointField(name=name, offset=4 * i, datatype=PointField.FLOAT32, count=1)
        for i, name in enumerate(FIELDS)
    ] + [PointField(name="id", offset=28, datatype=PointField.UINT32, count=1)]
    msg.is_bigendian, msg.point_step, msg.row_step = False, 32, 32 * n
    msg.data = points.tobytes()
    msg.is_dense = True
    return msg


def write_bag(path: Path, chunk_size: int = 1 << 20) -> list[tuple[str, int, bytes]]:
    """A small run: clouds of WIDTHS points, impact and injection events. Returns what was
    written, (topic, log_time_ns, cdr) in write order."""
    written = []
    with McapRecorder(
        path, metadata={"particle_sim.parameters": PARAMETERS}, chunk_size=chunk_size
    ) as rec:
        rec.add_topic(PARTICLES, CLOUD_TYPE)
        rec.add_topic(EVENTS, STRING_TYPE, qos_profile_yaml(depth=1000))
        rec.add_topic(
            MARKERS,
            "visualization_msgs/msg/MarkerArray",
            qos_profile_yaml(durability="transient_local", depth=1),
        )
        for k, n in enumerate(WIDTHS):
            t = 0.1 * k
            events = [{"type": "injected", "id": i, "t": t} for i in range(n)][:3] + [
                {
                    "type": "wall_impact",
                    "id": 10_000 + k,
                    "t": t,
                    "x": 0.1,
                    "y": 0.0,
                    "z": 0.05 * k,
                    "diameter": 2e-5,
                }
            ]
            for cdr, topic in [(serialize_message(make_cloud(n, t, seed=k)), PARTICLES)] + [
                (serialize_message(String(data=json.dumps(e))), EVENTS) for e in events
            ]:
                log_time = 1_700_000_000_000_000_000 + round(t * 1e9) + len(written)
                rec.write(topic, cdr, log_time)
                written.append((topic, log_time, cdr))
        rec.add_metadata("particle_sim.summary", {"frames": str(len(WIDTHS))})
    return written


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list]:
    path = tmp_path_factory.mktemp("bag") / "run.mcap"
    return path, write_bag(path, chunk_size=32 * 1024)


def run(*args: str, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run(args, capture_output=True, text=True, timeout=60, **kwargs)


# --- schemas ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "type_name",
    [
        CLOUD_TYPE,
        STRING_TYPE,
        "visualization_msgs/msg/MarkerArray",
        "diagnostic_msgs/msg/DiagnosticArray",
        "geometry_msgs/msg/PointStamped",
    ],
)
def test_definition_parsed_by_independent_decoders(type_name: str) -> None:
    from mcap_ros2._dynamic import generate_dynamic
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    text = message_definition(type_name)
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(text, type_name))
    package, _, name = type_name.split("/")
    msg = getattr(__import__(f"{package}.msg", fromlist=[name]), name)()
    if type_name == CLOUD_TYPE:
        msg = make_cloud(5, 1.25)
    cdr = serialize_message(msg)
    by_rosbags = store.deserialize_cdr(cdr, type_name)
    by_mcap_ros2 = generate_dynamic(type_name, text)[type_name](cdr)
    if type_name == CLOUD_TYPE:
        for decoded in (by_rosbags, by_mcap_ros2):
            assert decoded.width == 5 and decoded.header.stamp.nanosec == 250_000_000
            assert [f.name for f in decoded.fields] == [*FIELDS, "id"]
            assert bytes(decoded.data) == bytes(msg.data)


def test_definition_layout_matches_rosbag2() -> None:
    text = message_definition(CLOUD_TYPE)
    own = (REPO / ".venv/share/sensor_msgs/msg/PointCloud2.msg").read_text()
    assert text.startswith(own)
    blocks = text.split("\n" + "=" * 80 + "\n")
    assert [b.splitlines()[0] for b in blocks[1:]] == [
        "MSG: sensor_msgs/PointField",
        "MSG: std_msgs/Header",
        "MSG: builtin_interfaces/Time",
    ]


# --- round trip ------------------------------------------------------------------------------


def test_rerun_mcap_check_passes(bag) -> None:
    result = run(RERUN, "mcap", "check", str(bag[0]))
    assert result.returncode == 0, result.stdout + result.stderr
    assert "Issues" in result.stdout


def test_rerun_mcap_check_rejects_garbage(tmp_path: Path) -> None:
    (tmp_path / "bad.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\0" * 100)
    assert run(RERUN, "mcap", "check", str(tmp_path / "bad.mcap")).returncode != 0


def test_rosbags_reads_every_message(bag) -> None:
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import QosDurability, QosReliability

    path, written = bag
    with AnyReader([path]) as reader:
        by_topic = {c.topic: c for c in reader.connections}
        assert by_topic[PARTICLES].msgtype == CLOUD_TYPE
        assert by_topic[EVENTS].msgcount == len(written) - len(WIDTHS)
        qos = by_topic[MARKERS].ext.offered_qos_profiles[0]
        assert qos.durability == QosDurability.TRANSIENT_LOCAL and qos.depth == 1
        assert (
            by_topic[PARTICLES].ext.offered_qos_profiles[0].reliability == QosReliability.RELIABLE
        )
        rows = [
            (c.topic, t, raw, reader.deserialize(raw, c.msgtype))
            for c, t, raw in reader.messages()
        ]
    assert [(topic, t, bytes(raw)) for topic, t, raw, _ in rows] == written
    widths = [msg.width for topic, _, _, msg in rows if topic == PARTICLES]
    assert widths == list(WIDTHS)
    assert json.loads(rows[-1][3].data)["type"] == "wall_impact"


def test_mcap_library_summary_and_ros2_decoder(bag) -> None:
    path, written = bag
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header, summary = reader.get_header(), reader.get_summary()
        assert (header.profile, header.library) == ("ros2", "particle_sim")
        assert summary is not None and summary.statistics.message_count == len(written)
        assert len(summary.chunk_indexes) >= 2, "small chunk_size must give several chunks"
        assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
        assert all(c.message_index_offsets for c in summary.chunk_indexes)
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        assert {idx.name for idx in summary.metadata_indexes} == {
            "particle_sim.parameters",
            "particle_sim.summary",
        }
        decoded = [(c.topic, m.log_time, d) for _, c, m, d in reader.iter_decoded_messages()]
    assert [(topic, t) for topic, t, _ in decoded] == [(topic, t) for topic, t, _ in written]
    clouds = [d for topic, _, d in decoded if topic == PARTICLES]
    assert [c.width for c in clouds] == list(WIDTHS)
    points = np.frombuffer(bytes(clouds[-1].data), POINT_DTYPE)
    assert np.array_equal(points["id"], np.arange(WIDTHS[-1]))


def test_own_reader_round_trip(bag) -> None:
    path, written = bag
    assert is_complete(path)
    got = list(iter_messages(path))
    assert [(m.topic, m.log_time_ns, m.data) for m in got] == written
    assert [m.topic for m in iter_messages(path, [EVENTS])] == [
        t for t, _, _ in written if t == EVENTS
    ]
    cloud = decode(got[0].type_name, got[0].data)
    assert isinstance(cloud, PointCloud2) and cloud.width == WIDTHS[0]
    assert read_metadata(path) == {
        "particle_sim.parameters": PARAMETERS,
        "particle_sim.summary": {"frames": "5"},
    }


def test_rerun_mcap_convert_gives_points3d(bag, tmp_path: Path) -> None:
    rrd = tmp_path / "converted.rrd"
    result = run(RERUN, "mcap", "convert", str(bag[0]), "-o", str(rrd))
    assert result.returncode == 0, result.stderr
    verify = run(RERUN, "rrd", "verify", str(rrd))
    assert verify.returncode == 0, verify.stdout + verify.stderr
    printed = run(RERUN, "rrd", "print", str(rrd))
    assert printed.returncode == 0, printed.stderr
    particle_chunks = [line for line in printed.stdout.splitlines() if PARTICLES in line]
    assert any("Points3D:positions" in line for line in particle_chunks), printed.stdout[-3000:]


# --- kills, signals, failures ----------------------------------------------------------------

CHILD = """
import os, sys, signal
sys.path.insert(0, {repo!r})
from rclpy.serialization import serialize_message
from test_recording_mcap import CLOUD_TYPE, PARTICLES, make_cloud
from particle_sim.recording.mcap_writer import McapRecorder, RecordingError
path = {path!r}
rec = McapRecorder(path, chunk_size=16 * 1024)
rec.add_topic(PARTICLES, CLOUD_TYPE)
{setup}
size, n = os.path.getsize(path), 0
while n < 100_000:
    rec.write(PARTICLES, serialize_message(make_cloud(50, 0.01 * n, first_id=n)), 1000 + n)
    n += 1
    if os.path.getsize(path) != size:  # a chunk was closed and flushed
        size = os.path.getsize(path)
        print(n, flush=True)
"""


def start_child(path: Path, setup: str = "") -> subprocess.Popen:
    code = CHILD.format(repo=str(REPO), path=str(path), setup=textwrap.dedent(setup))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO / "tests"), str(REPO)]))
    return subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=env
    )


def wait_for_chunks(child: subprocess.Popen, count: int) -> None:
    """Wait until the child reported ``count`` chunks written to its file."""
    for _ in range(count):
        assert child.stdout.readline(), "child exited early"


def test_sigkill_leaves_closed_chunks_readable(tmp_path: Path) -> None:
    path, snapshot = tmp_path / "killed.mcap", tmp_path / "snapshot.mcap"
    child = start_child(path)
    try:
        wait_for_chunks(child, 3)
        snapshot.write_bytes(path.read_bytes())  # what was on disk after >= 2 closed chunks
    finally:
        child.kill()
        child.wait(10)
    assert child.returncode == -signal.SIGKILL
    assert not is_complete(path)
    got = list(iter_messages(path))
    assert len(got) >= len(list(iter_messages(snapshot))) > 0
    assert [m.log_time_ns for m in got] == list(range(1000, 1000 + len(got)))
    for m in got:
        cloud = decode(m.type_name, m.data)
        ids = np.frombuffer(bytes(cloud.data), POINT_DTYPE)["id"]
        assert ids[0] == m.log_time_ns - 1000 and cloud.width == 50
    recovered = run(
        RERUN, "mcap", "convert", "--recover", str(path), "-o", str(tmp_path / "k.rrd")
    )
    assert recovered.returncode == 0, recovered.stderr


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_handler_close_writes_summary(tmp_path: Path, sig: signal.Signals) -> None:
    path = tmp_path / "signalled.mcap"
    child = start_child(path, f"signal.signal({int(sig)}, lambda *_: (rec.close(), sys.exit(0)))")
    try:
        wait_for_chunks(child, 2)
        child.send_signal(sig)
        assert child.wait(20) == 0
    finally:
        child.kill()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.chunk_indexes
    assert summary.statistics.message_count == len(list(iter_messages(path))) > 0
    assert is_complete(path)


@pytest.mark.parametrize("where", ["missing/dir/run.mcap", "a_directory", "a_file/run.mcap"])
def test_unwritable_path_raises_naming_it(tmp_path: Path, where: str) -> None:
    (tmp_path / "a_directory").mkdir()
    (tmp_path / "a_file").write_text("")
    path = tmp_path / where
    with pytest.raises(RecordingError) as info:
        McapRecorder(path)
    assert info.value.path == str(path) and str(path) in str(info.value)


def test_disk_full_at_open_raises() -> None:
    with pytest.raises(RecordingError, match="/dev/full"):
        McapRecorder("/dev/full")


def test_disk_full_while_writing_fails_once(tmp_path: Path) -> None:
    """File size limit (EFBIG, like ENOSPC): one RecordingError, later writes are dropped."""
    path = tmp_path / "full.mcap"
    setup = """
    import resource
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (100_000, 100_000))
    import time
    errors = 0
    for n in range(400):
        try:
            rec.write(PARTICLES, serialize_message(make_cloud(50, 0.0, first_id=n)), 1000 + n)
        except RecordingError as exc:
            errors += 1
            assert str(path) in str(exc)
        time.sleep(0.001)  # let the writer thread keep up, so a write() sees the error
    for _ in range(2):
        try:
            rec.close()
        except RecordingError:
            errors += 1
    print(errors, rec.failed, flush=True)
    sys.exit(0)
    """
    child = start_child(path, setup)
    out, _ = child.communicate(timeout=60)
    assert child.returncode == 0
    assert out.split() == ["1", "True"]
    got = list(iter_messages(path))
    assert 0 < len(got) < 400
    assert [m.log_time_ns for m in got] == list(range(1000, 1000 + len(got)))


def test_api_edges_and_threads(tmp_path: Path) -> None:
    import threading

    from particle_sim.recording import SchemaError

    path = tmp_path / "edges.mcap"
    rec = McapRecorder(path, chunk_size=4096, compression="lz4")
    assert rec.add_topic(EVENTS, STRING_TYPE) == rec.add_topic(EVENTS, STRING_TYPE)
    with pytest.raises(ValueError, match="recorded as"):
        rec.add_topic(EVENTS, CLOUD_TYPE)
    with pytest.raises(ValueError, match="not registered"):
        rec.write("/nope", b"", 0)
    with pytest.raises(SchemaError, match="no_such_msgs"):
        rec.add_topic("/x", "no_such_msgs/msg/Thing")
    rec.add_topic(PARTICLES, CLOUD_TYPE)  # numbering unaffected by the failed registration
    rec.write(PARTICLES, serialize_message(make_cloud(3, 0.0)), 1)

    def writer(k: int) -> None:
        for i in range(200):
            rec.write_message(EVENTS, String(data=f"{k} {i}"), 1000 * k + i)

    threads = [threading.Thread(target=writer, args=(k,)) for k in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    rec.close()
    rec.close()
    rec.write(EVENTS, b"", 0)  # dropped after close
    assert not rec.failed
    texts = sorted(decode(m.type_name, m.data).data for m in iter_messages(path, [EVENTS]))
    assert texts == sorted(f"{k} {i}" for k in range(4) for i in range(200))


def test_the_writer_waits_for_its_gate_and_not_forever(tmp_path: Path, monkeypatch) -> None:
    """A clear gate holds what is queued (the node clears it while its engine advances); set,
    the queue is written at once; a wait that times out (GATE_HOLD_S) lets everything queued
    through after one wait, and close() does not hang."""
    import threading
    import time

    from particle_sim.recording import mcap_writer

    def written(rec: McapRecorder) -> int:
        return rec.written.message_count

    def until(predicate) -> None:
        deadline = time.monotonic() + 30.0
        while not predicate() and time.monotonic() < deadline:
            time.sleep(0.001)

    monkeypatch.setattr(mcap_writer, 'GATE_HOLD_S', 60.0)  # held until set, on any machine
    gate = threading.Event()
    data = serialize_message(String(data='x'))
    with McapRecorder(tmp_path / 'held.mcap', gate=gate) as rec:
        rec.add_topic('/t', 'std_msgs/msg/String')
        rec.write('/t', data, 1)
        time.sleep(0.05)
        assert written(rec) == 0
        rec.write('/t', data, 2)
        gate.set()
        until(lambda: written(rec) == 2)
        assert written(rec) == 2

    class TimingOut:
        """A gate whose wait returns as on a timeout once the test lets it."""

        def __init__(self) -> None:
            self.waits, self.release = 0, threading.Event()

        def wait(self, timeout: float) -> bool:
            self.waits += 1
            self.release.wait()
            return False

    never = TimingOut()
    with McapRecorder(tmp_path / 'never.mcap', gate=never) as rec:
        rec.add_topic('/t', 'std_msgs/msg/String')
        for k in range(50):
            rec.write('/t', data, k + 1)
        until(lambda: never.waits == 1)  # the writer holds the first message at its gate
        never.release.set()
        until(lambda: written(rec) == 50)
        assert written(rec) == 50
    assert never.waits == 1  # one wait, then everything queued
    assert sum(1 for _ in iter_messages(tmp_path / 'never.mcap')) == 50

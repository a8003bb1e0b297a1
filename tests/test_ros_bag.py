"""The node recording a split rosbag2 bag directory with a thinned cloud (issue 12's must-show):
thousands of live particles for ~20 s, SIGINT, then rosbags reads the directory back."""

import json
import resource
import signal
from collections import Counter

import numpy as np
import pytest
import yaml
from ros_client import connected_client, start_node, stop_node
from rosbags.rosbag2 import Reader
from test_replay_node import _intervene

from particle_sim.recording.bag_metadata import read_bag_files
from particle_sim.recording.mcap_reader import iter_messages
from particle_sim.recording.resimulate import resimulate

pytestmark = [pytest.mark.ros, pytest.mark.slow]

PARTICLES, EVENTS = '/particle_sim/particles', '/particle_sim/events'
INJECT = '/particle_sim/inject'
REQUEST = ('{{count: 300, position: {{r: 0.5, z: 2.5}}, spread: {{r: 0.9, theta: 6.283, z: 4.8}}, '
           'diameter: 5.0e-6, label: bag{i}}}')


def first_stamp(raw: bytes) -> tuple[int, int]:
    """(sec, nanosec) that a recorded message starts with: a rosgraph_msgs/Clock's clock, a
    PointCloud2's header stamp (CDR: 4-byte header, int32, uint32)."""
    return (int.from_bytes(raw[4:8], 'little', signed=True), int.from_bytes(raw[8:12], 'little'))


def cdr_string(raw: bytes) -> dict:
    """A recorded std_msgs/String event (CDR: 4-byte header, uint32 length, text, NUL)."""
    n = int.from_bytes(raw[4:8], 'little')
    return json.loads(raw[8:8 + n - 1])


def test_node_records_a_split_bag_with_the_cloud_at_5_hz(colcon_install, ros_env, tmp_path):
    bag = tmp_path / 'run'
    proc = start_node(colcon_install, ros_env, 'real_time_factor:=0.0002', f'record.bag:={bag}',
                      'record.max_bag_size:=3000000', 'record.cloud_rate:=5.0')
    sent = 0
    try:
        with connected_client() as c:
            for i in range(20):  # a request a second: 6000 particles by the end
                c.send(REQUEST.format(i=i))
                sent += 1
                c.spin_for(1.0)
            assert c.spin_until(lambda: len(c.of_type('injected')) == sent)
            live = int(c.diagnostics['live_particles'])
            received_injected = sorted(e['label'] for e in c.of_type('injected'))
    finally:
        out = stop_node(proc)
    assert proc.returncode == 0, out
    assert 'Traceback' not in out
    assert live >= 2000

    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    splits = sorted(bag.glob('*.mcap'))
    assert len(splits) >= 2 and len(meta['relative_file_paths']) == len(splits)
    with Reader(bag) as reader:
        messages = [(c.topic, t, raw) for c, t, raw in reader.messages()]
        declared = reader.message_count
    assert len(messages) == declared == meta['message_count']
    counts = Counter(topic for topic, _, _ in messages)
    assert counts == {t['topic_metadata']['name']: t['message_count']
                      for t in meta['topics_with_message_count'] if t['message_count']}
    # Every message once: no two recorded events or requests alike (each names its own ids,
    # label or time), every request received, every injection announced.
    for topic in (EVENTS, INJECT):
        raws = [raw for tp, _, raw in messages if tp == topic]
        assert len(set(raws)) == len(raws)
    assert counts[INJECT] == sent
    recorded_injected = sorted(event['label'] for event in map(cdr_string, (
        raw for tp, _, raw in messages if tp == EVENTS)) if event['type'] == 'injected')
    assert recorded_injected == received_injected
    # The cloud thinned to 5 Hz of wall time, of the frames the node made: at most 5 a second,
    # and one in each 0.2 s slot in which a tick came (on a loaded machine ticks come late or are
    # skipped, so wall-clock rates alone would measure the machine).
    cloud_times = np.array([t for tp, t, _ in messages if tp == PARTICLES]) * 1e-9
    tick_times = np.array([t for tp, t, _ in messages if tp == '/clock']) * 1e-9
    span = cloud_times[-1] - cloud_times[0]
    assert span > 15
    assert (len(cloud_times) - 1) / span <= 5.5
    ticks = tick_times[(tick_times >= cloud_times[0]) & (tick_times <= cloud_times[-1])]
    slots_with_a_tick = len(np.unique(np.floor((ticks - cloud_times[0]) / 0.2)))
    assert len(cloud_times) >= 0.9 * slots_with_a_tick, (len(cloud_times), slots_with_a_tick)
    # every recorded cloud is the frame of a recorded tick (its stamp is a /clock time)
    clock_stamps = {first_stamp(raw) for tp, _, raw in messages if tp == '/clock'}
    assert all(first_stamp(raw) in clock_stamps for tp, _, raw in messages if tp == PARTICLES)
    print(f'\n{len(cloud_times)} clouds in {span:.1f} s ({(len(cloud_times) - 1) / span:.2f} Hz) '
          f'of {len(ticks)} ticks ({len(ticks) / span:.1f} Hz), {slots_with_a_tick} slots of '
          '0.2 s with a tick')


def test_node_bag_with_interventions_resimulates_from_the_thinned_cloud(
        colcon_install, ros_env, tmp_path):
    bag = tmp_path / 'resim'
    proc = start_node(colcon_install, ros_env, 'real_time_factor:=0.05', f'record.bag:={bag}',
                      'record.max_bag_size:=100000', 'record.cloud_rate:=5.0')
    try:
        with connected_client() as c:
            _intervene(c)
            assert c.set_param('record.cloud_rate', 10.0).successful  # at run time
            refused = c.set_param('record.max_bag_size', 1000)
            assert not refused.successful and 'read-only' in refused.reason
            c.spin_for(1.0)
    finally:
        out = stop_node(proc)
    assert proc.returncode == 0, out
    assert len(list(bag.glob('*.mcap'))) >= 2
    report = resimulate(bag)
    assert report.ok, report.mismatches[:5]
    assert report.requests == 3 and report.frames >= 5 and report.max_deviation == 0.0


@pytest.mark.parametrize('policy', ['delete_oldest', 'stop'])
def test_node_disk_budget(colcon_install, ros_env, tmp_path, policy):
    """2 000 particles (64 kB a cloud, ~2 MB/s recorded; no trails, whose marker alone would
    be MBs) against a 1.5 MB budget."""
    bag = tmp_path / policy
    proc = start_node(colcon_install, ros_env, 'real_time_factor:=0.0001', f'record.bag:={bag}',
                      'record.max_bag_size:=300000', 'record.max_disk:=1500000',
                      f'record.disk_policy:={policy}', 'trail_length:=0')
    try:
        with connected_client() as c:
            c.send(REQUEST.format(i=0).replace('count: 300', 'count: 2000'))
            expected = 'recording_stopped' if policy == 'stop' else 'bag_split_deleted'
            assert c.spin_until(lambda: c.of_type(expected), 20.0), c.events[-3:]
            c.spin_for(2.5)
            diagnostics, message = dict(c.diagnostics), c.diagnostics_message
            notices = c.of_type(expected)
    finally:
        out = stop_node(proc)
    assert proc.returncode == 0, out
    assert 'record.max_disk' in notices[0]['reason']
    with Reader(bag) as reader:
        assert sum(1 for _ in reader.messages()) == reader.message_count > 0
    on_disk = sum(p.stat().st_size for p in bag.glob('*.mcap'))
    assert on_disk <= 1_500_000 * 1.1  # payload budget; lz4 and the index add or take a little
    if policy == 'stop':
        assert diagnostics['recording'].startswith('stopped: record.max_disk')
        assert 'recording stopped' in message
    else:
        assert 2 <= int(diagnostics['bag_deleted_splits']) <= len(notices)  # a second apart
        splits = [int(p.stem.rpartition('_')[2]) for p in bag.glob('*.mcap')]
        assert len(splits) >= 4  # ~5 splits of 300 kB in 1.5 MB: deleted one at a time
        assert diagnostics['recording'] == 'on'
        assert not (bag / f'{policy}_0.mcap').exists()


def test_sigkill_leaves_a_bag_that_opens_to_its_last_finished_split(
        colcon_install, ros_env, tmp_path):
    bag = tmp_path / 'killed'
    proc = start_node(colcon_install, ros_env, 'real_time_factor:=0.0002', f'record.bag:={bag}',
                      'record.max_bag_size:=1000000')
    try:
        with connected_client() as c:
            c.send(REQUEST.format(i=0).replace('count: 300', 'count: 2000'))
            assert c.spin_until(lambda: len(list(bag.glob('*.mcap'))) >= 4, 30.0)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    listed, unlisted = read_bag_files(bag)
    assert len(listed) >= 2 and unlisted
    with Reader(bag) as reader:
        listed_messages = sum(1 for _ in reader.messages())
        assert listed_messages == reader.message_count > 0
    assert len(list(iter_messages(bag))) >= listed_messages  # + the open split to its chunks


def test_disk_full_stops_the_bag_not_the_node(colcon_install, ros_env, tmp_path):
    """RLIMIT_FSIZE (1 MiB a file) stands in for a full disk; the splits are larger."""
    bag = tmp_path / 'full'
    limit = 1 << 20

    def small_disk() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    proc = start_node(colcon_install, ros_env, 'real_time_factor:=0.0002', f'record.bag:={bag}',
                      'record.max_bag_size:=5000000', preexec_fn=small_disk)
    try:
        with connected_client() as c:
            c.send(REQUEST.format(i=0).replace('count: 300', 'count: 2000'))
            assert c.spin_until(lambda: c.of_type('recording_failed'), 40.0)
            assert 'write failed' in c.of_type('recording_failed')[0]['reason']
            c.send(REQUEST.format(i=1))
            assert c.spin_until(lambda: c.labelled('bag1', {'injected'}), 10.0)
    finally:
        out = stop_node(proc)
    assert proc.returncode == 0, out
    assert 'Traceback' not in out
    assert yaml.safe_load((bag / 'metadata.yaml').read_text())  # still a valid file
    assert any(m.topic == PARTICLES for m in iter_messages(bag))  # to the last chunk

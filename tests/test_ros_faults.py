"""Faults around the node process: recording paths that cannot be written, a disk that fills
while recording, the signals that end it, and parameter updates it must refuse.

Behaviour chosen (node.py docstring): a recording that cannot be opened stops the node at start
(exit status 2, "cannot record: ..." naming the path and the reason); one that fails while
running is reported and stopped while the simulation goes on. SIGTERM is covered by
test_ros_process.py (recordings closed, status 0); the recorder itself under SIGKILL and
signal handlers by test_recording_mcap.py. Here the installed node does it.
"""

from __future__ import annotations

import json
import math
import resource
import signal
import time

import pytest
import rclpy
from ros_client import Client, start_node, stop_node

from particle_sim.recording.mcap_reader import decode, is_complete, iter_messages

pytestmark = [pytest.mark.ros,
              pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning")]

DOMAIN_RANGE = (141, 180)
RTF = 0.01


def _wait_for_bag(path, size: int = 1, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not (path.exists() and path.stat().st_size >= size) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert path.exists() and path.stat().st_size >= size


@pytest.mark.parametrize('where', ['missing directory', 'under a regular file', 'a directory',
                                   '/dev/full'])
def test_unwritable_recording_stops_the_node_at_start(colcon_install, ros_env, tmp_path, where):
    if where == 'missing directory':
        path = tmp_path / 'no' / 'such' / 'run.mcap'
    elif where == 'under a regular file':  # unwritable even as root (CI runs as root)
        (tmp_path / 'plain').write_text('')
        path = tmp_path / 'plain' / 'run.mcap'
    elif where == 'a directory':
        path = tmp_path
    else:
        path = '/dev/full'
    proc = start_node(colcon_install, ros_env, f'record.mcap:={path}')
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 2, out
    assert 'cannot record' in out and str(path) in out, out
    assert 'Traceback' not in out


@pytest.fixture
def client(ros_env):
    rclpy.init()
    c = Client()
    yield c
    c.node.destroy_node()
    rclpy.shutdown()


def test_disk_full_while_recording_stops_the_recording_not_the_node(
        colcon_install, ros_env, tmp_path, client):
    """RLIMIT_FSIZE stands in for a full disk: past 1 MiB every write fails (EFBIG; SIGXFSZ
    ignored). The node logs it, publishes `recording_failed`, says so in /diagnostics, and keeps
    simulating; the bag stays readable to its last chunk."""
    bag = tmp_path / 'full.mcap'
    limit = 1 << 20

    def small_disk() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    proc = start_node(colcon_install, ros_env, f'real_time_factor:={RTF}',
                      'forces.gravity:=false', f'record.mcap:={bag}', preexec_fn=small_disk)
    try:
        c = client
        assert c.wait_for_node()
        # 2000 particles make 56 kB clouds that fill the MiB in a second; of 25 um, so that the
        # engine's speed is not what is waited for (1 um ones slowed the simulation so far that
        # 2 ms of simulated time took longer than the test waited, on a loaded machine)
        c.send('{count: 2000, position: {r: 0.3, z: 0.5}, spread: {r: 0.4, theta: 6.283}, '
               'diameter: 25.0e-6, label: fill}')
        assert c.spin_until(lambda: c.of_type('recording_failed'), 120.0), 'no recording_failed'
        failed = c.of_type('recording_failed')[0]
        assert str(bag) in failed['reason'] and 'write failed' in failed['reason']
        assert c.spin_until(lambda: c.diagnostics.get('recording', '').startswith('recording'),
                            30.0)
        # the simulation goes on: 30 more ticks, each advancing simulated time
        seen = len(c.clock)
        assert c.spin_until(lambda: len(c.clock) > seen + 30, 120.0)
        times = [t for _, t in c.clock[seen:]]
        assert all(b > a for a, b in zip(times, times[1:], strict=False))
        c.send('{count: 2, label: after}')
        assert c.spin_until(lambda: c.labelled('after', {'injected'}), 60.0)
        assert proc.poll() is None
    finally:
        out = stop_node(proc, signal.SIGINT)
    assert proc.returncode == 0, out
    assert 'Traceback' not in out and 'recording stopped' in out
    assert bag.stat().st_size <= limit
    topics = [topic for topic, *_ in iter_messages(bag)]
    assert '/particle_sim/particles' in topics and not is_complete(bag)


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_signals_finalise_the_recording(colcon_install, ros_env, tmp_path, client, sig):
    """With requests in flight: the summary is written and every request received is in it."""
    bag = tmp_path / 'run.mcap'
    proc = start_node(colcon_install, ros_env, f'real_time_factor:={RTF}',
                      f'record.mcap:={bag}')
    c = client
    assert c.wait_for_node()
    for i in range(20):
        c.send(f'{{count: 5, position: {{r: 0.3, z: 1.0}}, label: sig{i}}}')
    assert c.spin_until(lambda: len(c.of_type('injected')) == 20, 20.0)
    out = stop_node(proc, sig)
    assert proc.returncode == 0, out
    assert 'Traceback' not in out
    assert is_complete(bag)
    topics = [topic for topic, *_ in iter_messages(bag)]
    assert topics.count('/particle_sim/inject') == 20
    events = [json.loads(decode(m.type_name, m.data).data)
              for m in iter_messages(bag, ['/particle_sim/events'])]
    assert sum(e['type'] == 'injected' for e in events) == 20


def test_sigkill_leaves_the_bag_readable_to_its_last_chunk(colcon_install, ros_env, tmp_path,
                                                           client):
    bag = tmp_path / 'killed.mcap'
    proc = start_node(colcon_install, ros_env, f'real_time_factor:={RTF}',
                      f'record.mcap:={bag}')
    c = client
    assert c.wait_for_node()
    c.send('{count: 2000, position: {r: 0.3, z: 0.5}, spread: {r: 0.4, theta: 6.283}, '
           'diameter: 1.0e-6, label: kill}')
    assert c.spin_until(lambda: c.labelled('kill', {'injected'}), 60.0)
    _wait_for_bag(bag, size=3 << 20)  # a few 1 MiB chunks closed
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    assert not is_complete(bag)
    messages = list(iter_messages(bag))
    topics = {topic for topic, *_ in messages}
    assert {'/particle_sim/particles', '/clock', '/particle_sim/inject'} <= topics
    assert sum(topic == '/particle_sim/particles' for topic, *_ in messages) >= 5


def test_invalid_parameter_updates_are_refused_with_a_reason(colcon_install, ros_env, client):
    """Beyond test_ros_node's runtime-parameter test (fixed parameters, negative rate, wrong
    type, unknown choice): non-finite values, out of range, and a change that would leave an
    inconsistent scenario; the node keeps its values and runs on."""
    proc = start_node(colcon_install, ros_env, f'real_time_factor:={RTF}')
    try:
        c = client
        assert c.wait_for_node()
        for name, value in [('real_time_factor', math.nan), ('real_time_factor', math.inf),
                            ('publish_rate', 1e6), ('max_step', 0.0), ('max_particles', 0),
                            ('gravity', [0.0, math.nan, 0.0]), ('gravity', [1.0]),
                            ('forces.drag_law', ''), ('chamber', 'srm')]:
            result = c.set_param(name, value)
            assert not result.successful, (name, value)
            assert result.reason, (name, value)
        c.clock.clear()
        c.spin_for(1.0)
        (w0, t0), (w1, t1) = c.clock[0], c.clock[-1]
        assert (t1 - t0) / (w1 - w0) == pytest.approx(RTF, rel=0.3)
        assert proc.poll() is None
    finally:
        out = stop_node(proc)
    assert proc.returncode == 0, out

"""`particle-sim replay`: summary, Rerun view, viewer launch, republishing on ROS, re-simulation.

The bag is made once per module by `particle-sim run` (a subprocess, as a user runs it).
"""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from particle_sim.recording import McapRecorder, decode, iter_messages, read_metadata
from particle_sim.recording.replay import read_channels
from particle_sim.recording.resimulate import ResimulationError, resimulate

REPO = Path(__file__).resolve().parents[1]
BV = REPO / 'msg_configs' / 'bv_reference.yaml'
VENV_BIN = Path(sys.executable).parent
REQUEST = """count: 60
position: {r: 0.5, theta: 0.0, z: 0.5}
spread: {r: 0.8, theta: 6.283, z: 0.5}
diameter: {min: 1.0e-6, max: 50.0e-6, distribution: log-uniform}
label: replay-test
"""
PARTICLES = '/particle_sim/particles'
INJECT = '/particle_sim/inject'
EVENTS = '/particle_sim/events'
ROS_DOMAIN = 117  # this module's own ROS_DOMAIN_ID


def particle_sim(*args, cwd, env=None, timeout=120):
    return subprocess.run([sys.executable, '-m', 'particle_sim.cli.main', *map(str, args)],
                          cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)


@pytest.fixture(scope='module')
def bag(tmp_path_factory) -> Path:
    work = tmp_path_factory.mktemp('replay')
    (work / 'req.yaml').write_text(REQUEST)
    out = particle_sim('run', '--params', BV, '--request', 'req.yaml', '--duration', '0.2',
                       '--mcap', 'run.mcap', cwd=work)
    assert out.returncode == 0, out.stderr
    return work / 'run.mcap'


def rewrite(src: Path, dst: Path, params=None, request=None) -> Path:
    """A copy of a bag with some parameters and the applied request's fields changed."""
    metadata = read_metadata(src)
    metadata['particle_sim.parameters'].update(params or {})
    channels = read_channels(src)
    with McapRecorder(dst, metadata=metadata) as out:
        for topic, info in channels.items():
            out.add_topic(topic, info.type_name, info.qos_yaml)
        for topic, type_name, log_time, data in iter_messages(src):
            event = json.loads(decode(type_name, data).data) if topic == EVENTS else {}
            if request and event.get('type') == 'injected':  # the request as applied
                msg = decode(type_name, data)
                msg.data = json.dumps(dict(event, request=dict(event['request'], **request)))
                out.write_message(topic, msg, log_time)
            else:
                out.write(topic, data, log_time)
    return dst


def recorded_widths(path: Path) -> list[int]:
    return [decode(m.type_name, m.data).width for m in iter_messages(path, [PARTICLES])]


def test_summary_lists_topics_and_parameters(bag):
    out = particle_sim('replay', bag, cwd=bag.parent)
    assert out.returncode == 0, out.stderr
    for topic in (PARTICLES, INJECT, '/particle_sim/events', '/clock'):
        assert topic in out.stdout
    assert 'sensor_msgs/msg/PointCloud2' in out.stdout
    assert '  seed: 0' in out.stdout and 'chamber: bv' in out.stdout


@pytest.mark.parametrize('case', ['missing', 'not-mcap', 'no-particles'])
def test_unusable_bags_exit_2(tmp_path, case):
    path = tmp_path / 'x.mcap'
    if case == 'not-mcap':
        path.write_text('count: 5\n')
    elif case == 'no-particles':
        with McapRecorder(path) as out:
            out.add_topic('/chatter', 'std_msgs/msg/String')
    out = particle_sim('replay', path, '--resimulate', cwd=tmp_path)
    assert out.returncode == 2
    expected = {'missing': 'No such file', 'not-mcap': 'not an MCAP',
                'no-particles': f'no {PARTICLES} topic'}[case]
    assert expected in out.stderr


def test_resimulate_reproduces_the_run_exactly(bag):
    out = particle_sim('replay', bag, '--resimulate', cwd=bag.parent)
    assert out.returncode == 0, out.stdout + out.stderr
    assert 'reproduced' in out.stdout and 'max position deviation 0 m' in out.stdout


def test_resimulate_in_process_is_exact(bag):
    report = resimulate(bag)
    assert report.ok and report.max_deviation == 0.0
    assert report.frames == len(recorded_widths(bag)) == 7  # t = 0, 1/30, ..., 0.2 s
    assert report.requests == 1 and report.rejected == 0


@pytest.mark.parametrize('tamper', [{'params': {'seed': '1'}},
                                    {'request': {'position': {'r': 0.4, 'theta': 0.0, 'z': 0.5}}},
                                    {'params': {'bv.inlet_velocity': '51.0'}}],
                         ids=['seed', 'request', 'inlet_velocity'])
def test_tampered_bag_fails_the_comparison(bag, tmp_path, tamper):
    report = resimulate(rewrite(bag, tmp_path / 'tampered.mcap', **tamper))
    assert not report.ok and report.mismatches and report.max_deviation > 0.0


def test_tampered_bag_exits_1(bag, tmp_path):
    tampered = rewrite(bag, tmp_path / 'tampered.mcap', params={'seed': '7'})
    out = particle_sim('replay', tampered, '--resimulate', cwd=tmp_path)
    assert out.returncode == 1, out.stdout + out.stderr
    assert 'MISMATCH' in out.stdout and 'positions deviate' in out.stdout


def test_resimulate_refuses_bad_parameters(bag, tmp_path):
    with pytest.raises(ResimulationError, match='seed'):
        resimulate(rewrite(bag, tmp_path / 'bad.mcap', params={'seed': '-3'}))


def test_rrd_output_verifies(bag, tmp_path):
    out = particle_sim('replay', bag, '--rrd', tmp_path / 'view.rrd', cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    verify = subprocess.run([str(VENV_BIN / 'rerun'), 'rrd', 'verify', str(tmp_path / 'view.rrd')],
                            capture_output=True, text=True, timeout=60)
    assert verify.returncode == 0, verify.stdout + verify.stderr


def test_spawn_starts_the_viewer_on_the_rrd(bag, tmp_path):
    argv_file = tmp_path / 'viewer_argv.json'
    viewer = tmp_path / 'fake_rerun'
    viewer.write_text(f'#!{sys.executable}\nimport json, sys\n'
                      f'open({str(argv_file)!r}, "w").write(json.dumps(sys.argv[1:]))\n')
    viewer.chmod(0o755)
    env = dict(os.environ, PARTICLE_SIM_RERUN=str(viewer))
    out = particle_sim('replay', bag, '--spawn', cwd=tmp_path, env=env)
    assert out.returncode == 0, out.stderr
    deadline = time.monotonic() + 10
    while not argv_file.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    (rrd,) = json.loads(argv_file.read_text())
    assert rrd.endswith('.rrd') and Path(rrd).stat().st_size > 0


@pytest.mark.ros
def test_ros_republishes_the_clouds_in_order_at_the_recorded_pace(bag, tmp_path, monkeypatch):
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import PointCloud2

    monkeypatch.setenv('ROS_DOMAIN_ID', str(ROS_DOMAIN))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    rate = 0.5
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ROS_DOMAIN)
    node = rclpy.create_node('replay_listener', context=context)
    received: list[tuple[float, int, int]] = []
    node.create_subscription(
        PointCloud2, PARTICLES,
        lambda m: received.append((time.monotonic(), m.width,
                                   m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)),
        QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    executor = rclpy.executors.SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        proc = subprocess.Popen(
            [sys.executable, '-m', 'particle_sim.cli.main', 'replay', str(bag), '--ros',
             '--rate', str(rate), '--wait', '10'],
            cwd=tmp_path, env=dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            text=True)
        deadline = time.monotonic() + 30
        while proc.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
        stdout, stderr = proc.communicate(timeout=10)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
    assert proc.returncode == 0, stdout + stderr
    assert [w for _, w, _ in received] == recorded_widths(bag)
    stamps = [s for _, _, s in received]
    assert stamps == sorted(stamps)
    # run bags are logged at simulation time: 0.2 s recorded, 0.4 s at rate 0.5
    span = received[-1][0] - received[0][0]
    assert span == pytest.approx((stamps[-1] - stamps[0]) * 1e-9 / rate, rel=0.3)  # not 1x

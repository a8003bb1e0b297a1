"""The node as a user meets it: the colcon-installed `particle_sim_node` in its own process,
driven over topics, services and parameters from this test's rclpy node."""

from __future__ import annotations

import math
import subprocess

import numpy as np
import pytest
from conftest import REPO, install_env
from geometry_msgs.msg import PointStamped
from ros_client import Client, connected_client, make_cloud, start_node, stop_node
from std_srvs.srv import SetBool, Trigger

from particle_sim.engine.simulation import Simulation
from particle_sim.physics.parameters import scenario
from particle_sim.physics.params_file import read_params_file
from particle_sim.recording.point_cloud import CLOUD_FIELDS, cloud_to_arrays

# lark (imported by rosidl's parser for the parameter services' type descriptions) imports the
# deprecated sre_* modules of Python 3.11.
pytestmark = [pytest.mark.ros,
              pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning")]

RTF = 0.05
RATE = 30.0  # publish_rate of bv_reference.yaml, Hz
A, L = 0.1, 0.5  # BV reference chamber radius and length, m
TERMINAL = {'wall_impact', 'headwall', 'exit'}


@pytest.fixture(scope='module')
def node_process(colcon_install, ros_env):
    proc = start_node(colcon_install, ros_env, f'real_time_factor:={RTF}',
                      'forces.gravity:=false')
    yield proc
    out = stop_node(proc)
    assert proc.returncode == 0, out
    assert 'Traceback' not in out, out


@pytest.fixture(scope='module')
def client(node_process):
    with connected_client() as c:
        yield c


@pytest.fixture
def fresh(client):
    """A reset, running node with the test's parameters, and an empty event log."""
    client.call(client.pause, SetBool.Request(data=False))
    client.call(client.reset, Trigger.Request())
    client.events.clear()
    client.cloud = None
    return client


def _live(c: Client) -> dict[str, np.ndarray]:
    return cloud_to_arrays(c.cloud)


def test_installed_executable_runs_on_the_venv_python(colcon_install):
    exe = colcon_install / 'particle_sim' / 'lib' / 'particle_sim' / 'particle_sim_node'
    shebang = exe.read_text().splitlines()[0]
    assert shebang.startswith('#!') and '.venv/bin/python' in shebang


def test_cloud_layout_and_positions_inside_the_chamber(fresh):
    fresh.set_paused(True)
    fresh.send('{count: 50, position: {r: 0.5, z: 1.0}, spread: {r: 0.6, theta: 6.283, '
               'z: 1.0}, label: layout}')
    assert fresh.spin_until(lambda: fresh.cloud is not None and fresh.cloud.width == 50)
    msg = fresh.cloud
    assert [(f.name, f.offset, f.datatype, f.count) for f in msg.fields] == [
        (name, 4 * i, t, 1) for i, (name, t) in enumerate(CLOUD_FIELDS)]
    assert (msg.height, msg.point_step, msg.row_step) == (1, 32, 32 * 50)
    assert msg.is_dense and not msg.is_bigendian and msg.header.frame_id == 'chamber'
    p = _live(fresh)
    assert np.all(np.hypot(p['x'], p['y']) < A) and np.all((p['z'] > 0) & (p['z'] < L))
    assert np.all(p['diameter'] == np.float32(25e-6))
    injected = fresh.labelled('layout', {'injected'})[0]
    assert sorted(p['id']) == list(range(injected['first_id'], injected['last_id'] + 1))


def test_particles_move_as_the_flow_says(fresh):
    """Inner vortex (r/a = 0.3 < 1/sqrt 2): swirl with the sign of u_theta, axial flow to +z."""
    sim = Simulation(scenario(read_params_file(REPO / 'msg_configs' / 'bv_reference.yaml')))
    u_theta = sim.gas_velocity(np.array([[0.3 * A, 0.0, 0.25]]))[0, 1]  # at theta = 0: u_y
    fresh.set_paused(True)
    # from z/a = 0.5 the gas needs ~15 ms (9 ticks at RTF 0.05) to carry them out: a loaded
    # machine may deliver a later cloud than the first one past t0 + 2 ms
    fresh.send('{count: 20, position: {r: 0.3, z: 0.5}, spread: {theta: 6.283}, '
               'diameter: 1.0e-6, label: flow}')
    assert fresh.spin_until(lambda: fresh.cloud is not None and fresh.cloud.width == 20)
    first, t0 = _live(fresh), fresh.cloud_time()
    fresh.set_paused(False)
    assert fresh.spin_until(lambda: fresh.cloud_time() > t0 + 0.002)
    later = _live(fresh)
    common, i0, i1 = np.intersect1d(first['id'], later['id'], return_indices=True)
    assert len(common) >= 10
    # The swirl turns a particle many times between two frames (u_theta ~ 170 m/s at
    # r = 3 cm), so its sense shows in the angular momentum, not in the angle moved.
    momentum = later['x'] * later['vy'] - later['y'] * later['vx']
    assert np.all(np.sign(momentum) == np.sign(u_theta))
    assert np.all(later['z'][i1] > first['z'][i0])
    assert np.all(later['vz'] > 0)


def test_every_injected_particle_gets_one_final_event(fresh):
    fresh.send('{count: 20, position: {r: 0.5, z: 0.5}, spread: {r: 0.8, theta: 6.283}, '
               'diameter: {min: 1.0e-6, max: 20.0e-6, distribution: log-uniform}, label: fate}')
    assert fresh.spin_until(lambda: len(fresh.labelled('fate', TERMINAL)) >= 20, 30.0)
    injected = fresh.labelled('fate', {'injected'})
    assert [e['count'] for e in injected] == [20]
    ids = sorted(e['id'] for e in fresh.labelled('fate', TERMINAL))
    assert ids == list(range(injected[0]['first_id'], injected[0]['last_id'] + 1))
    for e in fresh.labelled('fate', TERMINAL):
        assert {'t', 'x', 'y', 'z', 'r_over_a', 'z_over_a', 'diameter'} <= set(e)
        assert e['steps'] > 0 and e['rejected'] >= 0  # the tracer's steps for this particle
        if e['type'] == 'exit':
            assert e['z_over_a'] == pytest.approx(L / A)


BAD_REQUESTS = [
    ('{count: [', ''),
    ('colour: red', 'colour'),
    ('diameter: -1.0e-6', 'diameter'),
    ('diameter: .nan', 'diameter'),
    ('position: {r: 1.5}', 'position.r'),
    ('count: 100000000', 'count'),
]


def test_bad_requests_are_rejected_naming_the_field(fresh):
    for text, _ in BAD_REQUESTS:
        fresh.send(text)
    rejected = lambda: [e for e in fresh.events if e['type'] == 'rejected']  # noqa: E731
    assert fresh.spin_until(lambda: len(rejected()) == len(BAD_REQUESTS))
    assert [e['field'] for e in rejected()] == [field for _, field in BAD_REQUESTS]
    assert all(e['reason'] for e in rejected())
    assert not [e for e in fresh.events if e['type'] == 'injected']
    fresh.send('{count: 2, label: alive}')
    assert fresh.spin_until(lambda: fresh.labelled('alive', {'injected'}))


def test_clicked_point_injects_the_default_particle(fresh):
    fresh.set_paused(True)
    point = PointStamped()
    point.header.frame_id = 'chamber'
    point.point.x, point.point.y, point.point.z = 0.05, 0.0, 0.2
    fresh.clicked.publish(point)
    assert fresh.spin_until(lambda: fresh.labelled('clicked_point', {'injected'}))
    assert fresh.labelled('clicked_point', {'injected'})[0]['count'] == 1
    assert fresh.spin_until(lambda: fresh.cloud is not None and fresh.cloud.width == 1)
    assert _live(fresh)['diameter'][0] == np.float32(25e-6)
    point.header.frame_id = 'map'
    fresh.clicked.publish(point)
    point.header.frame_id = 'chamber'
    point.point.x = 0.2
    fresh.clicked.publish(point)
    assert fresh.spin_until(lambda: len([e for e in fresh.events if e['type'] == 'rejected']) == 2)
    assert [e['field'] for e in fresh.events if e['type'] == 'rejected'] == [
        'header.frame_id', 'point']


def test_injectmake_cloud(fresh):
    fresh.set_paused(True)
    k = 10
    points = {'x': np.linspace(-0.05, 0.05, k), 'y': np.zeros(k), 'z': np.full(k, 0.1),
              'diameter': np.full(k, 10e-6)}
    fresh.inject_cloud.publish(make_cloud(points))
    assert fresh.spin_until(lambda: fresh.labelled('inject_cloud', {'injected'}))
    assert fresh.labelled('inject_cloud', {'injected'})[0]['count'] == k
    assert fresh.spin_until(lambda: fresh.cloud is not None and fresh.cloud.width == k)
    assert np.allclose(_live(fresh)['diameter'], 10e-6)
    short = make_cloud(points)
    short.data = short.data[:-4]
    fresh.inject_cloud.publish(short)
    fresh.inject_cloud.publish(make_cloud({'x': points['x'], 'y': points['y']}))
    fresh.inject_cloud.publish(make_cloud(dict(points, x=np.full(k, 0.2))))
    fresh.inject_cloud.publish(make_cloud(points, frame='map'))
    rejected = lambda: [e['field'] for e in fresh.events if e['type'] == 'rejected']  # noqa: E731
    assert fresh.spin_until(lambda: len(rejected()) == 4)
    assert rejected() == ['data', 'z', 'x, y', 'header.frame_id']


def test_pause_clear_and_reset(fresh):
    fresh.set_paused(True)
    fresh.send('{count: 5, position: {r: 0.3, z: 1.0}, diameter: 1.0e-6, label: services}')
    assert fresh.spin_until(lambda: fresh.cloud is not None and fresh.cloud.width == 5)
    fresh.spin_for(0.3)
    t_paused = fresh.sim_time()
    fresh.spin_for(0.5)
    assert fresh.sim_time() == t_paused
    frozen = _live(fresh)
    assert fresh.cloud.width == 5
    assert fresh.call(fresh.pause, SetBool.Request(data=False)).success
    assert fresh.spin_until(lambda: fresh.cloud_time() > t_paused + 0.005)
    assert not np.array_equal(_live(fresh)['z'], frozen['z'])
    assert fresh.call(fresh.clear, Trigger.Request()).success
    assert fresh.spin_until(lambda: fresh.cloud.width == 0)
    t_clear = fresh.sim_time()
    assert fresh.spin_until(lambda: fresh.sim_time() > t_clear)
    assert fresh.call(fresh.reset, Trigger.Request()).success
    assert fresh.spin_until(lambda: fresh.sim_time() < t_clear)
    assert fresh.sim_time() < 0.01


def _tick_advance(c: Client, seconds: float) -> float:
    """Median simulated time (s) between consecutive /clock stamps: what a tick advances, the
    real-time factor over the publish rate, however late the ticks come on a busy machine (the
    wall-clock rate of /clock measures the machine; the node reports it in /diagnostics)."""
    c.clock.clear()
    assert c.spin_until(lambda: len(c.clock) > 20, max(seconds, 60.0))
    return float(np.median(np.diff([t for _, t in c.clock])))


def test_clock_advances_at_the_real_time_factor(fresh):
    assert _tick_advance(fresh, 2.0) == pytest.approx(RTF / RATE, rel=1e-6)


def test_runtime_parameters(fresh):
    result = fresh.set_param('real_time_factor', 0.1)
    assert result.successful, result.reason
    try:
        assert _tick_advance(fresh, 1.5) == pytest.approx(0.1 / RATE, rel=1e-6)
    finally:
        assert fresh.set_param('real_time_factor', RTF).successful
    assert fresh.set_param('forces.gravity', True).successful
    assert fresh.set_param('forces.gravity', False).successful
    refused = fresh.set_param('chamber_radius', 0.2)
    assert not refused.successful
    assert refused.reason == 'Trying to set a read-only parameter: chamber_radius.'
    negative = fresh.set_param('publish_rate', -1.0)
    assert not negative.successful and negative.reason
    wrong_type = fresh.set_param('publish_rate', 30)
    assert not wrong_type.successful
    assert not fresh.set_param('forces.drag_law', 'newton').successful
    assert _tick_advance(fresh, 1.0) == pytest.approx(RTF / RATE, rel=1e-6)


def test_inject_command_publishes_a_request_file(fresh, colcon_install, ros_env, tmp_path):
    request = tmp_path / 'request.yaml'
    request.write_text('count: 3\nposition: {r: 0.2, z: 0.5}\nlabel: from-cli\n')
    exe = colcon_install / 'particle_sim' / 'lib' / 'particle_sim' / 'particle-sim'
    done = subprocess.run([str(exe), 'inject', str(request), '--wait', '60'],
                          env=install_env(colcon_install, ros_env), capture_output=True,
                          text=True, timeout=180)
    assert done.returncode == 0, done.stderr
    assert fresh.spin_until(lambda: fresh.labelled('from-cli', {'injected'}))
    assert fresh.labelled('from-cli', {'injected'})[0]['count'] == 3


def test_node_reports_no_nan_positions_and_finite_events(fresh):
    fresh.send('{count: 100, position: {r: 0.5, z: 0.01}, spread: {r: 0.9, theta: 6.283}, '
               'diameter: {min: 1.0e-6, max: 50.0e-6, distribution: log-uniform}, label: many}')
    assert fresh.spin_until(lambda: fresh.cloud is not None and fresh.cloud.width > 0)
    fresh.spin_for(0.5)
    p = _live(fresh)
    assert all(np.all(np.isfinite(p[n])) for n in ('x', 'y', 'z', 'vx', 'vy', 'vz'))
    assert all(math.isfinite(e['x']) for e in fresh.labelled('many', TERMINAL))


def test_diagnostics_give_steps_and_the_engine_slows_instead_of_the_tick(fresh):
    """/diagnostics reports the tracer's steps per tick; with more work than a tick can hold
    (12 000 particles of 25 um near the headwall at real-time factor 1, each living ~0.1 s in
    ~450 steps: ~5e6 steps, over a second of the tracer for 0.1 s of simulated time; 3 000 were
    enough before the tracer's linear part took the strain and the shear, but now leave within
    the 2 s the achieved factor is taken over) the engine advances less per tick and the
    achieved real-time factor says so."""
    fresh.send('{count: 12000, position: {r: 0.5, z: 0.01}, spread: {r: 0.8, theta: 6.283}, '
               'diameter: 25.0e-6, label: heavy}')
    assert fresh.spin_until(lambda: fresh.labelled('heavy', {'injected'}))
    assert fresh.set_param('real_time_factor', 1.0).successful
    try:
        assert fresh.spin_until(lambda: float(fresh.diagnostics.get('steps_per_tick', 0)) > 0
                                and float(fresh.diagnostics['real_time_factor'] or 0) == 1.0
                                and float(fresh.diagnostics['real_time_factor_achieved']) < 0.5,
                                60.0), fresh.diagnostics
        assert int(fresh.diagnostics['steps_total']) > 0
        assert float(fresh.diagnostics['rejected_steps_per_tick']) >= 0
    finally:
        assert fresh.set_param('real_time_factor', RTF).successful
        assert fresh.call(fresh.clear, Trigger.Request()).success

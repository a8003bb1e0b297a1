"""A bag recorded by the node, with run-time interventions, re-simulated exactly."""

import pytest
from mcap.reader import make_reader
from ros_client import connected_client, start_node, stop_node
from std_srvs.srv import SetBool, Trigger

from particle_sim.recording.resimulate import resimulate

pytestmark = pytest.mark.ros

REQUEST = ('{count: 30, position: {r: 0.5, z: 0.5}, spread: {r: 0.8, theta: 6.283}, '
           'diameter: {min: 1.0e-6, max: 50.0e-6, distribution: log-uniform}, label: replay}')


def test_node_bag_with_parameter_change_pause_clear_and_reset_resimulates(
        colcon_install, ros_env, tmp_path):
    bag = tmp_path / 'node.mcap'
    proc = start_node(colcon_install, ros_env, 'real_time_factor:=0.05',
                      f'record.mcap:={bag}')
    try:
        with connected_client() as c:
            _intervene(c)
    finally:
        out = stop_node(proc)
    assert proc.returncode == 0, out
    with open(bag, 'rb') as f:
        channels = make_reader(f).get_summary().channels.values()
    qos = {ch.topic: ch.metadata['offered_qos_profiles'] for ch in channels}
    assert 'durability: volatile' in qos['/particle_sim/markers']  # one durability per topic
    assert 'transient_local' not in qos['/particle_sim/markers']
    assert 'durability: transient_local' in qos['/particle_sim/chamber']  # the latched outline
    report = resimulate(bag)
    assert report.ok, report.mismatches[:5]
    assert report.requests == 3 and report.frames > 20 and report.points > 0
    assert report.max_deviation == 0.0


def _intervene(c) -> None:
    """Inject, change parameters, pause, clear, reset: every kind of outside change."""
    c.send(REQUEST)
    assert c.spin_until(lambda: c.of_type('injected'))
    c.spin_for(0.5)
    assert c.set_param('forces.saffman', False).successful
    assert c.set_param('real_time_factor', 0.08).successful
    c.spin_for(0.5)
    assert c.call(c.pause, SetBool.Request(data=True)).success
    c.spin_for(0.3)
    assert c.call(c.pause, SetBool.Request(data=False)).success
    assert c.call(c.clear, Trigger.Request()).success
    c.send(REQUEST)
    assert c.spin_until(lambda: len(c.of_type('injected')) == 2)
    c.spin_for(0.5)
    assert c.call(c.reset, Trigger.Request()).success
    c.send(REQUEST)
    assert c.spin_until(lambda: len(c.of_type('injected')) == 3)
    c.spin_for(0.5)
    kinds = [e['type'] for e in c.events]
    assert {'parameters', 'pause', 'clear', 'reset'} <= set(kinds)

"""What a newcomer sees: the installed node on the reference scenario's params file and nothing
else (no overrides), clicked and injected into as a user would, watched on `~/particles` and
`~/markers`."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import PointStamped
from ros_client import connected_client, start_node, stop_node
from sensor_msgs.msg import PointCloud2
from visualization_msgs.msg import MarkerArray

from particle_sim.physics.parameters import SPECS
from particle_sim.recording.point_cloud import cloud_to_arrays

pytestmark = [pytest.mark.ros,
              pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning")]

PUBLISH_RATE = 30.0  # Hz, the reference files' publish_rate


@pytest.fixture(scope='module')
def client(colcon_install, ros_env):
    proc = start_node(colcon_install, ros_env)
    try:
        with connected_client() as c:
            c.markers = []
            c.node.create_subscription(MarkerArray, '/particle_sim/markers', c.markers.append, 10)
            yield c
    finally:
        out = stop_node(proc)
        assert proc.returncode == 0, out


def test_slow_motion_is_the_default():
    assert SPECS['real_time_factor'].default == 0.01


def test_a_clicked_point_stays_on_screen_for_seconds(client):
    """The click of issue 10 (at (0.05, 0, 0.01) m: 26 ms of simulated life) is in published
    frames for more than a second of wall time at the default real-time factor."""
    frames: list[float] = []

    def holds_it(msg) -> None:
        ids = cloud_to_arrays(msg)['id']
        if clicked and np.isin(clicked, ids).any():
            frames.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)

    clicked: list[int] = []
    client.node.create_subscription(PointCloud2, '/particle_sim/particles', holds_it, 50)
    point = PointStamped()
    point.header.frame_id = 'chamber'
    point.point.x, point.point.y, point.point.z = 0.05, 0.0, 0.01
    client.clicked.publish(point)
    assert client.spin_until(lambda: client.labelled('clicked_point', {'injected'}))
    clicked.append(client.labelled('clicked_point', {'injected'})[0]['first_id'])
    assert client.spin_until(
        lambda: any(e['type'] in ('exit', 'wall_impact', 'headwall') and e['id'] == clicked[0]
                    for e in client.events), timeout=30.0)
    assert len(frames) >= PUBLISH_RATE, f'in {len(frames)} frames only'


def test_a_particle_that_ends_in_its_first_tick_shows_in_the_markers(client):
    """Injected a hair below the exit plane it exits in its first advance (a single cloud holds
    it, at its injection point: the engine advances after the tick publishes); the `fates`
    markers show where it went."""
    client.markers.clear()
    client.send('{count: 1, position: {r: 0.05, theta: 0.0, z: 4.99999}, label: instant}')
    assert client.spin_until(lambda: client.labelled('instant', {'exit'}))
    end = client.labelled('instant', {'exit'})[0]

    def shown() -> bool:
        for array in client.markers:
            for m in array.markers:
                if m.ns == 'fates' and any(abs(p.z - end['z']) < 1e-6 and abs(p.x - end['x'])
                                           < 1e-6 for p in m.points):
                    return True
        return False

    assert client.spin_until(shown, timeout=5.0)

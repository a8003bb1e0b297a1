"""Message conversions and parameter checks of the ros layer; no ROS graph needed."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2, PointField
from visualization_msgs.msg import Marker, MarkerArray

from particle_sim.physics.parameters import PARAMETERS, ParameterError, defaults
from particle_sim.recording import display, point_cloud
from particle_sim.ros import messages
from particle_sim.ros.parameters import check_changes, descriptor

# lark (imported by rosidl's parser) imports the deprecated sre_* modules of Python 3.11.
pytestmark = pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning")


def _state(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(6, n)), rng.uniform(1e-6, 5e-5, n), np.arange(n, dtype=np.uint32) + 7


def _reference_cloud(state, diameter, ids, stamp_ns: int, frame: str) -> PointCloud2:
    """The same cloud built the ordinary way, with rclpy message objects."""
    n = len(ids)
    points = np.zeros(n, point_cloud.CLOUD_DTYPE)
    for row, name in enumerate(('x', 'y', 'z', 'vx', 'vy', 'vz')):
        points[name] = state[row]
    points['diameter'], points['id'] = diameter, ids
    msg = PointCloud2(height=1, width=n, is_bigendian=False, point_step=32, row_step=32 * n,
                      is_dense=True)
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 10**9)
    msg.fields = [PointField(name=name, offset=4 * i, datatype=t, count=1)
                  for i, (name, t) in enumerate(point_cloud.CLOUD_FIELDS)]
    msg.data = points.tobytes()
    return msg


@pytest.mark.parametrize('n', [0, 1, 5, 1000])
def test_cloud_cdr_matches_rclpy_serialisation(n):
    state, diameter, ids = _state(n)
    ours = point_cloud.particle_cloud(state, diameter, ids, 12_345_678_901, 'chamber')
    reference = _reference_cloud(state, diameter, ids, 12_345_678_901, 'chamber')
    theirs = serialize_message(reference)
    # Fast CDR leaves alignment padding uninitialised, so compare modulo padding: the same
    # length, and each side decodes to the same message.
    assert len(ours) == len(theirs)
    assert deserialize_message(ours, PointCloud2) == reference
    assert deserialize_message(theirs, PointCloud2) == deserialize_message(ours, PointCloud2)


def test_empty_cloud_keeps_point_step():
    msg = deserialize_message(point_cloud.particle_cloud(
        np.zeros((6, 0)), np.zeros(0), np.zeros(0, np.uint32), 0, 'chamber'), PointCloud2)
    assert (msg.point_step, msg.width, msg.row_step, len(msg.data)) == (32, 0, 0, 0)
    assert [f.name for f in msg.fields] == [name for name, _ in point_cloud.CLOUD_FIELDS]


def test_cloud_decode_round_trip():
    state, diameter, ids = _state(100)
    msg = deserialize_message(point_cloud.particle_cloud(state, diameter, ids, 0, 'chamber'),
                              PointCloud2)
    arrays = point_cloud.cloud_to_arrays(msg)
    for row, name in enumerate(('x', 'y', 'z', 'vx', 'vy', 'vz')):
        assert np.allclose(arrays[name], state[row].astype(np.float32))
    assert np.array_equal(arrays['id'], ids) and arrays['id'].dtype == np.uint32
    assert np.allclose(arrays['diameter'], diameter.astype(np.float32))


def _bad(change):
    state, diameter, ids = _state(4)
    msg = _reference_cloud(state, diameter, ids, 0, 'chamber')
    change(msg)
    with pytest.raises(point_cloud.CloudError) as err:
        point_cloud.cloud_to_arrays(msg)
    return err.value.field


def test_malformed_clouds_are_refused_naming_the_field():
    assert _bad(lambda m: setattr(m, 'data', bytes(m.data)[:-1])) == 'data'
    assert _bad(lambda m: setattr(m, 'row_step', 31 * 4)) == 'row_step'
    assert _bad(lambda m: setattr(m, 'point_step', 0)) == 'point_step'
    assert _bad(lambda m: setattr(m, 'is_bigendian', True)) == 'is_bigendian'
    assert _bad(lambda m: setattr(m.fields[7], 'offset', 30)) == 'id'
    assert _bad(lambda m: setattr(m.fields[1], 'datatype', 42)) == 'y'
    assert _bad(lambda m: setattr(m.fields[2], 'count', 3)) == 'z'


def test_sphere_list_is_capped_and_coloured_by_diameter():
    positions = np.random.default_rng(1).normal(size=(20_000, 3))
    diameters = np.geomspace(1e-6, 1e-4, 20_000)
    spec = messages.sphere_list('particles', positions, diameters, 5000, 0.1)
    assert spec.points.shape == (5000, 3) and spec.colors.shape == (5000, 4)
    assert np.array_equal(spec.points[0], positions[0])
    assert not np.allclose(spec.colors[0], spec.colors[-1])  # small and large differ
    small = messages.sphere_list('particles', positions[:10], diameters[:10], 5000, 0.1)
    assert np.array_equal(small.points, positions[:10])


def test_marker_array_cdr_decodes_to_the_markers():
    positions = np.random.default_rng(2).normal(size=(30, 3))
    specs = messages.chamber_outline(0.1, 0.5) + [
        messages.sphere_list('particles', positions, np.full(30, 25e-6), 10, 0.1)]
    data = messages.marker_array(specs, 1_500_000_000, 'chamber')
    decoded = deserialize_message(data, MarkerArray)
    assert [(m.ns, m.id, m.type, m.action) for m in decoded.markers] == [
        ('', 0, Marker.SPHERE_LIST, Marker.DELETEALL), ('chamber', 0, Marker.LINE_LIST, 0),
        ('particles', 0, Marker.SPHERE_LIST, 0)]
    spheres = decoded.markers[2]
    assert len(spheres.points) == len(spheres.colors) == 10
    assert spheres.points[3].x == positions[display.sample_evenly(30, 10)[3], 0]
    assert spheres.header.frame_id == 'chamber' and spheres.header.stamp.sec == 1
    assert spheres.pose.orientation.w == 1.0
    assert len(serialize_message(decoded)) == len(data)
    outline = decoded.markers[1].points
    assert len(outline) % 2 == 0 and max(np.hypot(p.x, p.y) for p in outline) <= 0.1 + 1e-12


def test_trails_follow_particles_by_id():
    trails = display.Trails(length=3, capacity=2)
    ids = np.array([0, 1, 2], np.uint32)
    for k in range(4):
        trails.update(ids, np.vstack([np.arange(3.0) + 10 * k, np.zeros(3), np.zeros(3)]))
    assert len(trails.ids) == 2
    seg = trails.segments().reshape(-1, 2, 3)
    assert len(seg) == 2 * 2  # two particles, (length - 1) segments each
    assert np.all(seg[:, 1, 0] - seg[:, 0, 0] == 10.0)  # each joins consecutive positions
    strips = trails.strips(limit=5)  # the same paths as polylines, oldest point first
    assert [s[:, 0].tolist() for s in strips] == [[10.0, 20.0, 30.0], [11.0, 21.0, 31.0]]
    assert len(trails.strips(limit=1)) == 1
    trails.update(np.array([2, 5], np.uint32), np.zeros((3, 2)))  # 0 and 1 left
    assert sorted(trails.ids) == [2, 5] and len(trails.segments()) == 0
    assert trails.strips(limit=5) == []  # one point each: no line yet


def test_descriptors_carry_units_and_ranges():
    by_name = {p.name: descriptor(p) for p in PARAMETERS}
    radius = by_name['chamber_radius']
    assert '[m]' in radius.description and 'fixed at start' in radius.description
    assert radius.floating_point_range[0].from_value == pytest.approx(1e-4)
    assert by_name['max_particles'].integer_range[0].to_value == 10_000_000
    assert 'run time' in by_name['publish_rate'].description


def test_parameters_that_cannot_change_are_read_only():
    """`ros2 param describe` shows `Read only: true` for the geometry, the gas, the frames and
    the recording, and rclpy refuses a change of them before our callback runs."""
    read_only = {p.name for p in PARAMETERS if descriptor(p).read_only}
    assert {'chamber', 'chamber_radius', 'length_ratio', 'frame_id', 'parent_frame',
            'gas.density', 'record.mcap', 'seed'} <= read_only
    assert not read_only & {'forces.saffman', 'real_time_factor', 'publish_rate', 'tolerance',
                            'markers.rate', 'gravity'}
    assert read_only == {p.name for p in PARAMETERS if not p.runtime}


def test_static_transform_is_the_identity_from_the_parent_frame():
    t = messages.static_transform('world', 'chamber')
    assert (t.header.frame_id, t.child_frame_id) == ('world', 'chamber')
    tr, q = t.transform.translation, t.transform.rotation
    assert (tr.x, tr.y, tr.z, q.x, q.y, q.z, q.w) == (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    assert t.header.stamp.sec == 0 and t.header.stamp.nanosec == 0


def test_node_help_prints_usage_without_starting(capsys):
    from particle_sim.ros.node import main

    main(['particle_sim_node', '--help', '--ros-args', '-p', 'chamber:=srm'])
    out = capsys.readouterr().out
    assert out.startswith('usage: particle_sim_node') and '--params-file' in out
    assert all(f'  {p.name} = ' in out for p in PARAMETERS)


def test_check_changes_refuses_fixed_and_bad_values():
    current = defaults()
    assert check_changes([Parameter('forces.saffman', value=False)], current) == {
        'forces.saffman': False}
    assert check_changes([Parameter('chamber_radius', value=0.1)], current) == {}
    with pytest.raises(ParameterError, match='cannot change at run time: restart the node'):
        check_changes([Parameter('chamber_radius', value=0.2)], current)
    with pytest.raises(ParameterError, match='gravity'):
        check_changes([Parameter('gravity', value=[0.0, float('nan'), 0.0])], current)
    assert check_changes([Parameter('use_sim_time', value=True)], current) == {}

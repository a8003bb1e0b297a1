"""Property tests of the `~/inject_cloud` decoder: any PointCloud2 gives a valid batch or a
CloudError naming a field with a reason; no other exception escapes.

Two generators: arbitrary layouts (random field names, datatypes, offsets, counts, point_step,
row_step, width, height, endianness and data lengths, most of them inconsistent), and valid
layouts of the node's fields holding arbitrary values (NaN, inf, huge, outside the chamber).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sensor_msgs.msg import PointCloud2, PointField

from particle_sim.recording.point_cloud import _NUMPY_TYPES, CloudError, cloud_to_arrays
from particle_sim.ros.messages import cloud_batch

A, L = 0.1, 0.5  # chamber radius and length, m
MAX_COUNT = 50
DIAMETER, DENSITY = 25e-6, 1000.0
NAMES = ('x', 'y', 'z', 'vx', 'vy', 'vz', 'diameter', 'density')
SETTINGS = settings(max_examples=400, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


def _message(fields, point_step, row_step, width, height, data, bigendian=False,
             frame='chamber') -> PointCloud2:
    msg = PointCloud2(height=height, width=width, point_step=point_step, row_step=row_step,
                      is_bigendian=bigendian, is_dense=False)
    msg.header.frame_id = frame
    msg.fields = [PointField(name=n, offset=o, datatype=t, count=c) for n, o, t, c in fields]
    msg.data = bytes(data)
    return msg


def check_decoded(msg: PointCloud2) -> None:
    """The property: a decoded dict / batch that is sound, or a CloudError with a reason."""
    try:
        arrays = cloud_to_arrays(msg)
    except CloudError as exc:
        assert isinstance(exc.field, str) and exc.reason
    else:
        assert set(arrays) == {f.name for f in msg.fields}
        assert all(len(v) == msg.width * msg.height for v in arrays.values())
    try:
        batch = cloud_batch(msg, 'chamber', A, L, MAX_COUNT, DIAMETER, DENSITY)
    except CloudError as exc:
        assert isinstance(exc.field, str) and exc.field and exc.reason
        return
    k = len(batch.positions)
    assert 1 <= k <= MAX_COUNT and batch.positions.shape == (k, 3)
    assert np.all(np.isfinite(batch.positions))
    assert np.all(np.hypot(batch.positions[:, 0], batch.positions[:, 1]) < A)
    assert np.all((batch.positions[:, 2] > 0) & (batch.positions[:, 2] < L))
    assert batch.velocities is None or (batch.velocities.shape == (k, 3)
                                        and np.all(np.isfinite(batch.velocities)))
    assert batch.diameters.shape == (k,) and np.all((batch.diameters > 0)
                                                    & (batch.diameters <= 1e-2))
    assert batch.densities.shape == (k,) and np.all(np.isfinite(batch.densities)
                                                    & (batch.densities > 0))


field_names = st.one_of(st.sampled_from(NAMES), st.text(max_size=6))
field = st.tuples(field_names, st.integers(0, 80), st.integers(0, 12), st.integers(0, 3))


@st.composite
def arbitrary_clouds(draw) -> PointCloud2:
    fields = draw(st.lists(field, max_size=10))
    point_step = draw(st.integers(0, 72))
    width, height = draw(st.integers(0, 12)), draw(st.integers(0, 4))
    row_step = draw(st.one_of(st.just(point_step * width),
                              st.integers(0, 4 * max(point_step * width, 1))))
    length = draw(st.one_of(st.just(row_step * height), st.integers(0, 2 * row_step * height + 8)))
    data = draw(st.binary(min_size=length, max_size=length))
    return _message(fields, point_step, row_step, width, height, data,
                    bigendian=draw(st.booleans()),
                    frame=draw(st.sampled_from(['chamber', 'chamber', 'map', ''])))


@SETTINGS
@given(arbitrary_clouds())
def test_arbitrary_layouts_give_a_batch_or_a_reason(msg):
    check_decoded(msg)


values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.floats(-0.12, 0.12), st.floats(0.0, 0.6), st.floats(1e-7, 2e-4),
    st.sampled_from([0.0, -0.0, np.nan, np.inf, -np.inf, 1e-320, 1e300]))
numeric_types = st.sampled_from(sorted(_NUMPY_TYPES))


@st.composite
def valid_layout_clouds(draw) -> tuple[PointCloud2, dict[str, np.ndarray]]:
    """A consistent layout (packed or padded fields, row padding, several rows) of a subset of
    the node's fields with arbitrary values; returns the message and the values written."""
    names = draw(st.lists(st.sampled_from(NAMES), unique=True, max_size=len(NAMES)))
    if draw(st.booleans()):
        names = ['x', 'y', 'z'] + [n for n in names if n not in ('x', 'y', 'z')]
    types = [draw(st.sampled_from([7, 8]) if draw(st.booleans()) else numeric_types)
             for _ in names]
    offsets, offset = [], 0
    for t in types:
        offset += draw(st.integers(0, 3))
        offsets.append(offset)
        offset += np.dtype(_NUMPY_TYPES[t]).itemsize
    point_step = offset + draw(st.integers(0, 4))
    width, height = draw(st.integers(0, 8)), draw(st.integers(1, 3))
    row_step = point_step * width + draw(st.integers(0, 5))
    dtype = np.dtype({'names': names, 'formats': [_NUMPY_TYPES[t] for t in types],
                      'offsets': offsets, 'itemsize': max(point_step, 1)})
    points = np.zeros(width * height, dtype)
    written = {}
    for name, t in zip(names, types, strict=True):
        raw = np.array(draw(st.lists(values, min_size=width * height,
                                     max_size=width * height)), float)
        if t in (7, 8):
            with np.errstate(over='ignore'):
                points[name] = raw
        else:
            info = np.iinfo(_NUMPY_TYPES[t])
            points[name] = np.clip(np.nan_to_num(raw), info.min, info.max).astype(
                _NUMPY_TYPES[t])
        written[name] = points[name].astype(float)
    rows = np.zeros((height, row_step), np.uint8)
    packed = points.view(np.uint8).reshape(height, -1)[:, :point_step * width]
    rows[:, :point_step * width] = packed
    msg = _message(list(zip(names, offsets, types, [1] * len(names), strict=True)),
                   point_step, row_step, width, height, rows.tobytes())
    return msg, written


@SETTINGS
@given(valid_layout_clouds())
def test_valid_layouts_decode_their_values_or_refuse_them(case):
    msg, written = case
    check_decoded(msg)
    if msg.point_step == 0:
        return
    arrays = cloud_to_arrays(msg)
    for name, values_written in written.items():
        np.testing.assert_array_equal(arrays[name].astype(float), values_written)


@pytest.mark.parametrize('value', [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize('name', NAMES)
def test_one_non_finite_value_refuses_the_batch_naming_its_field(name, value):
    k = 4
    good = {'x': np.full(k, 0.01), 'y': np.zeros(k), 'z': np.full(k, 0.2),
            'vx': np.zeros(k), 'vy': np.zeros(k), 'vz': np.zeros(k),
            'diameter': np.full(k, 1e-5), 'density': np.full(k, 900.0)}
    good[name] = good[name].copy()
    good[name][2] = value
    dtype = np.dtype({'names': list(NAMES), 'formats': ['<f8'] * len(NAMES),
                      'offsets': [8 * i for i in range(len(NAMES))]})
    arr = np.zeros(k, dtype)
    for n in NAMES:
        arr[n] = good[n]
    msg = _message([(n, 8 * i, 8, 1) for i, n in enumerate(NAMES)], 64, 64 * k, k, 1,
                   arr.tobytes())
    with pytest.raises(CloudError) as refused:
        cloud_batch(msg, 'chamber', A, L, MAX_COUNT, DIAMETER, DENSITY)
    assert name in refused.value.field and refused.value.reason

"""sensor_msgs/PointCloud2 of the live particles, to CDR bytes from numpy and back to arrays.

The node publishes these bytes, the recorders store the same bytes, and a replay decodes them
here: one layout (`CLOUD_FIELDS`: x, y, z, vx, vy, vz, diameter as float32, id as uint32, SI),
one encoder, one decoder. ROS-free: the bytes are written by `cdr.CdrWriter`; the decoder takes
any object with a PointCloud2's fields (an rclpy message or a decoded MCAP record).
"""

from __future__ import annotations

import numpy as np

from .cdr import CdrWriter

__all__ = ["CLOUD_DTYPE", "CLOUD_FIELDS", "POINT_STEP", "CloudError", "cloud_to_arrays",
           "particle_cloud"]

# sensor_msgs/PointField datatypes
INT8, UINT8, INT16, UINT16, INT32, UINT32, FLOAT32, FLOAT64 = range(1, 9)
_NUMPY_TYPES = {INT8: 'i1', UINT8: 'u1', INT16: '<i2', UINT16: '<u2', INT32: '<i4',
                UINT32: '<u4', FLOAT32: '<f4', FLOAT64: '<f8'}

CLOUD_FIELDS = (('x', FLOAT32), ('y', FLOAT32), ('z', FLOAT32), ('vx', FLOAT32),
                ('vy', FLOAT32), ('vz', FLOAT32), ('diameter', FLOAT32), ('id', UINT32))
POINT_STEP = 32
CLOUD_DTYPE = np.dtype({'names': [name for name, _ in CLOUD_FIELDS],
                        'formats': [_NUMPY_TYPES[t] for _, t in CLOUD_FIELDS],
                        'offsets': [4 * i for i in range(len(CLOUD_FIELDS))],
                        'itemsize': POINT_STEP})

MAX_FIELD_NAME = 32  # characters of a PointField name (it is quoted in rejections)


class CloudError(ValueError):
    """A PointCloud2 refused: `field` names what is wrong (a message field or a point field)."""

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f'{field}: {reason}')
        self.field = field
        self.reason = reason


def particle_cloud(state: np.ndarray, diameter: np.ndarray, ids: np.ndarray,
                   stamp_ns: int, frame_id: str) -> bytes:
    """CDR bytes of the live PointCloud2: state (6, n) SI, diameter (n,) m, ids (n,) uint32."""
    n = len(ids)
    points = np.empty(n, CLOUD_DTYPE)
    for row, name in enumerate(('x', 'y', 'z', 'vx', 'vy', 'vz')):
        points[name] = state[row, :n]
    points['diameter'] = diameter[:n]
    points['id'] = ids[:n]
    w = CdrWriter()
    w.header(stamp_ns, frame_id)
    w.uint32(1)  # height
    w.uint32(n)  # width
    w.uint32(len(CLOUD_FIELDS))
    for name, datatype in CLOUD_FIELDS:
        w.string(name)
        w.uint32(CLOUD_DTYPE.fields[name][1])
        w.uint8(datatype)
        w.uint32(1)
    w.boolean(False)  # is_bigendian
    w.uint32(POINT_STEP)
    w.uint32(POINT_STEP * n)  # row_step
    w.array(points.view(np.uint8), 1)
    w.boolean(True)  # is_dense: every point is a live, finite particle
    return w.bytes()


def _field_label(name: str, index: int) -> str:
    """The field's name, or `fields[i]` for a name not fit to quote (empty, long, unprintable)."""
    if 0 < len(name) <= MAX_FIELD_NAME and name.isprintable():
        return name
    return f'fields[{index}]'


def cloud_to_arrays(msg) -> dict[str, np.ndarray]:
    """Point fields of a sensor_msgs/PointCloud2 as 1-D arrays (float64 for floating fields).

    Validates the layout (field types and counts, offsets inside point_step, row_step and the data
    length, little-endian, names of 1 to `MAX_FIELD_NAME` printable characters) and raises
    CloudError naming the offending field.
    """
    if msg.is_bigendian:
        raise CloudError('is_bigendian', 'big-endian clouds are not supported')
    if msg.point_step <= 0:
        raise CloudError('point_step', 'must be positive')
    names, formats, offsets = [], [], []
    for i, f in enumerate(msg.fields):
        label = _field_label(f.name, i)
        if label != f.name:
            raise CloudError(label, f'name must be 1 to {MAX_FIELD_NAME} printable characters')
        if f.datatype not in _NUMPY_TYPES:
            raise CloudError(label, f'unknown datatype {f.datatype}')
        if f.count != 1:
            raise CloudError(label, f'count {f.count} is not supported (only 1)')
        size = np.dtype(_NUMPY_TYPES[f.datatype]).itemsize
        if f.offset + size > msg.point_step:
            raise CloudError(label, f'offset {f.offset} + {size} bytes exceeds point_step '
                             f'{msg.point_step}')
        if f.name in names:
            raise CloudError(label, 'duplicate field')
        names.append(f.name)
        formats.append(_NUMPY_TYPES[f.datatype])
        offsets.append(f.offset)
    width, height = msg.width, msg.height
    if msg.row_step < msg.point_step * width:
        raise CloudError('row_step', f'{msg.row_step} < point_step * width '
                         f'({msg.point_step * width})')
    data = np.frombuffer(msg.data, np.uint8)
    if len(data) != msg.row_step * height:
        raise CloudError('data', f'{len(data)} bytes, expected row_step * height '
                         f'({msg.row_step * height})')
    dtype = np.dtype({'names': names, 'formats': formats, 'offsets': offsets,
                      'itemsize': msg.point_step})
    rows = data.reshape(height, msg.row_step)[:, :msg.point_step * width]
    points = np.ascontiguousarray(rows).view(dtype).reshape(-1)
    return {name: points[name].astype(float if points[name].dtype.kind == 'f'
                                      else points[name].dtype) for name in names}

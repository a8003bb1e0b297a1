"""Message conversions of the node: the live PointCloud2, MarkerArrays, and decoding clouds.

The hot messages are serialised straight to CDR bytes from numpy (see `cdr`): rclpy publishes
bytes as a serialized message, and the MCAP recorder stores the same bytes. Nothing here loops
over points in Python.

Display choices (markers are for eyes; the cloud carries the physics):

- Particle spheres: one SPHERE_LIST (ns 'particles', id 0), at most `markers.max_particles`
  sampled evenly over the live set, coloured by diameter on the recording layer's fixed log
  colour map (1-100 um), drawn `SPHERE_SCALE` of the chamber radius wide (a 25 um particle is
  invisible at true size in a 0.1 m chamber).
- Trails: one LINE_LIST (ns 'trails', id 0) of the last `trail_length` positions of at most
  `MAX_TRAILS` particles (50-point trails of 5000 particles would be 12 MB per message).
- Wall impacts: one SPHERE_LIST (ns 'wall_impacts', id 0) of the most recent impacts, capped at
  `markers.max_particles`.
- Hot spots: one CUBE_LIST (ns 'hot_spots', id 0) of the wall bins hit so far (the node's
  hot-spot map, engine.hot_spots), on the chamber surface, coloured by impact energy per area
  (log scale over the map's range).
- Chamber: LINE_LIST rings and generators (ns 'chamber', id 0), preceded by a DELETEALL so the
  latched array also clears a viewer after a reset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..recording.rerun_recorder import diameter_colours, heat_colours
from .cdr import CdrWriter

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

# visualization_msgs/Marker types and actions
LINE_LIST, CUBE_LIST, SPHERE_LIST = 5, 6, 7
ADD, DELETEALL = 0, 3
SPHERE_SCALE = 0.02  # sphere diameter / chamber radius
HOT_SPOT_SCALE = 0.04  # hot-spot cube edge / chamber radius
MAX_TRAILS = 200
_IDENTITY_POSE = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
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


def outside_chamber(x: np.ndarray, y: np.ndarray, z: np.ndarray, radius: float,
                    length: float) -> tuple[str, str] | None:
    """(field, reason) if a point (m) is not finite or not strictly inside the chamber, else
    None."""
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y)) and np.all(np.isfinite(z))):
        return 'x, y, z', 'must be finite'
    if np.any(np.hypot(x, y) >= radius):
        return 'x, y', f'outside the chamber (r >= a = {radius} m)'
    if np.any((z <= 0.0) | (z >= length)):
        return 'z', f'outside the chamber (z must be in (0, L = {length} m))'
    return None


@dataclass(frozen=True)
class CloudBatch:
    """A validated `~/inject_cloud` batch: positions (k, 3) m, velocities (k, 3) m/s or None
    (the gas velocity), diameters (k,) m, densities (k,) kg/m^3, all finite."""

    positions: np.ndarray
    velocities: np.ndarray | None
    diameters: np.ndarray
    densities: np.ndarray


def cloud_batch(msg, frame_id: str, radius: float, length: float, max_count: int,
                diameter: float, density: float) -> CloudBatch:
    """The particles of an `~/inject_cloud` PointCloud2, or CloudError naming the field.

    Refused: another frame than `frame_id`, a layout `cloud_to_arrays` refuses, no x, y or z, no
    points or more than `max_count`, a point not strictly inside the chamber (radius, length m),
    some but not all of vx, vy, vz, non-finite values, a diameter outside (0, 0.01] m, a density
    that is not positive. Missing diameter and density fields take `diameter` (m) and `density`
    (kg/m^3).
    """
    if msg.header.frame_id != frame_id:
        raise CloudError('header.frame_id', f'{msg.header.frame_id!r} is not {frame_id!r}')
    f = cloud_to_arrays(msg)
    for name in ('x', 'y', 'z'):
        if name not in f:
            raise CloudError(name, 'missing (x, y, z are required)')
    k = len(f['x'])
    if k == 0:
        raise CloudError('width', 'no points')
    if k > max_count:
        raise CloudError('width', f'{k} points exceed max_request_count {max_count}')
    outside = outside_chamber(f['x'], f['y'], f['z'], radius, length)
    if outside:
        raise CloudError(*outside)
    given = [name for name in ('vx', 'vy', 'vz') if name in f]
    velocities = None
    if given:
        if len(given) < 3:
            missing = next(n for n in ('vx', 'vy', 'vz') if n not in f)
            raise CloudError(missing, 'missing (give all of vx, vy, vz or none)')
        velocities = np.column_stack([f['vx'], f['vy'], f['vz']]).astype(float)
        if not np.all(np.isfinite(velocities)):
            raise CloudError('vx, vy, vz', 'must be finite')
    diameters = f['diameter'].astype(float) if 'diameter' in f else np.full(k, diameter)
    if not np.all((diameters > 0.0) & (diameters <= 1e-2)):
        raise CloudError('diameter', 'must be in (0, 0.01] m')
    densities = f['density'].astype(float) if 'density' in f else np.full(k, density)
    if not np.all(np.isfinite(densities) & (densities > 0.0)):
        raise CloudError('density', 'must be positive and finite')
    positions = np.column_stack([f['x'], f['y'], f['z']]).astype(float)
    return CloudBatch(positions, velocities, diameters, densities)


@dataclass(frozen=True)
class MarkerSpec:
    """One visualization_msgs/Marker of the kinds the node publishes (identity pose, no text).

    points (k, 3) m; colors (k, 4) RGBA 0..1 or None; scale (m); color RGBA.
    """

    ns: str
    type: int
    points: np.ndarray
    scale: tuple[float, float, float]
    color: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    colors: np.ndarray | None = None
    action: int = ADD
    id: int = 0


def marker_array(markers: list[MarkerSpec], stamp_ns: int, frame_id: str) -> bytes:
    """CDR bytes of a visualization_msgs/MarkerArray holding `markers`."""
    w = CdrWriter()
    w.uint32(len(markers))
    for m in markers:
        w.header(stamp_ns, frame_id)
        w.string(m.ns)
        w.int32(m.id)
        w.int32(m.type)
        w.int32(m.action)
        w.float64s(*_IDENTITY_POSE)
        w.float64s(*m.scale)
        w.float32s(*m.color)
        w.int32(0)  # lifetime: forever
        w.uint32(0)
        w.boolean(False)  # frame_locked
        w.array(np.asarray(m.points, '<f8').reshape(-1, 3), 8)
        colors = np.zeros((0, 4), '<f4') if m.colors is None else m.colors
        w.array(np.asarray(colors, '<f4'), 4)
        w.string('')  # texture_resource
        w.header(0, '')  # texture: sensor_msgs/CompressedImage
        w.string('')
        w.uint32(0)
        w.uint32(0)  # uv_coordinates
        w.string('')  # text
        w.string('')  # mesh_resource
        w.string('')  # mesh_file.filename
        w.uint32(0)  # mesh_file.data
        w.boolean(False)  # mesh_use_embedded_materials
    return w.bytes()


def sample_evenly(n: int, cap: int) -> np.ndarray:
    """At most `cap` indices spread evenly over range(n)."""
    if n <= cap:
        return np.arange(n)
    return np.arange(cap) * n // cap


def _rgba(diameters: np.ndarray) -> np.ndarray:
    rgba = np.ones((len(diameters), 4), np.float32)
    rgba[:, :3] = diameter_colours(diameters) / np.float32(255.0)
    return rgba


def sphere_list(ns: str, positions: np.ndarray, diameters: np.ndarray, cap: int,
                radius: float) -> MarkerSpec:
    """A SPHERE_LIST of at most `cap` of the (n, 3) positions (m), coloured by diameter (m)."""
    idx = sample_evenly(len(positions), cap)
    size = SPHERE_SCALE * radius
    return MarkerSpec(ns, SPHERE_LIST, positions[idx], (size, size, size),
                      colors=_rgba(diameters[idx]))


def hot_spot_cubes(points: np.ndarray, energy_per_area: np.ndarray, radius: float
                   ) -> MarkerSpec:
    """A CUBE_LIST of hot-spot bins at points (k, 3) m coloured by energy per area (J/m^2)."""
    size = HOT_SPOT_SCALE * radius
    colors = np.ones((len(points), 4), np.float32)
    colors[:, :3] = heat_colours(energy_per_area) / 255.0
    return MarkerSpec('hot_spots', CUBE_LIST, points, (size, size, size), colors=colors)


def chamber_outline(radius: float, length: float, rings: int = 4,
                    generators: int = 8) -> list[MarkerSpec]:
    """DELETEALL, then the chamber wireframe as a LINE_LIST (rings and generators, m)."""
    theta = np.linspace(0.0, 2.0 * np.pi, 73)
    circle = np.column_stack([radius * np.cos(theta), radius * np.sin(theta)])
    segments = []
    for z in np.linspace(0.0, length, rings + 1):
        ring = np.column_stack([circle, np.full(len(theta), z)])
        segments.append(np.stack([ring[:-1], ring[1:]], axis=1).reshape(-1, 3))
    phi = np.linspace(0.0, 2.0 * np.pi, generators, endpoint=False)
    foot = np.column_stack([radius * np.cos(phi), radius * np.sin(phi), np.zeros(generators)])
    top = foot + np.array([0.0, 0.0, length])
    segments.append(np.stack([foot, top], axis=1).reshape(-1, 3))
    lines = np.concatenate(segments)
    width = 0.005 * radius
    return [delete_all(),
            MarkerSpec('chamber', LINE_LIST, lines, (width, 0.0, 0.0), (0.63, 0.63, 0.67, 0.6))]


def delete_all() -> MarkerSpec:
    return MarkerSpec('', SPHERE_LIST, np.zeros((0, 3)), (1.0, 1.0, 1.0), action=DELETEALL)


class Trails:
    """Ring buffer of the last `length` positions of up to `capacity` particles, keyed by id.

    `pos` is (length, m, 3) float64 for the m tracked ids; `filled` counts the valid slots of each
    particle; `head` is the slot written next. Dead particles leave, new ones take free places.
    """

    def __init__(self, length: int, capacity: int = MAX_TRAILS) -> None:
        self.length = length
        self.capacity = capacity
        self.ids = np.zeros(0, np.uint32)
        self.filled = np.zeros(0, np.int64)
        self.pos = np.zeros((length, 0, 3))
        self.head = 0

    def update(self, live_ids: np.ndarray, positions: np.ndarray) -> None:
        """Append the current positions (3, n) m of the live particles (ids sorted ascending)."""
        if self.length < 2:
            return
        n = len(live_ids)
        j = np.searchsorted(live_ids, self.ids)
        alive = (j < n) & (live_ids[np.minimum(j, n - 1)] == self.ids) if n else \
            np.zeros(len(self.ids), bool)
        self.ids, self.filled, j = self.ids[alive], self.filled[alive], j[alive]
        self.pos = self.pos[:, alive]
        free = self.capacity - len(self.ids)
        if free > 0 and n > len(self.ids):
            untracked = np.ones(n, bool)
            untracked[j] = False
            new = np.flatnonzero(untracked)
            new = new[sample_evenly(len(new), free)]
            self.ids = np.concatenate([self.ids, live_ids[new]])
            self.filled = np.concatenate([self.filled, np.zeros(len(new), np.int64)])
            self.pos = np.concatenate([self.pos, np.zeros((self.length, len(new), 3))], axis=1)
            j = np.concatenate([j, new])
        self.pos[self.head] = positions[:, j].T
        self.filled = np.minimum(self.filled + 1, self.length)
        self.head = (self.head + 1) % self.length

    def segments(self) -> np.ndarray:
        """(2 s, 3) LINE_LIST endpoints joining consecutive stored positions, m."""
        ages = np.arange(1, self.length)
        newer = (self.head - ages) % self.length
        older = (self.head - ages - 1) % self.length
        valid = self.filled[None, :] > ages[:, None]
        return np.stack([self.pos[older][valid], self.pos[newer][valid]], axis=1).reshape(-1, 3)

    def strips(self, limit: int) -> list[np.ndarray]:
        """Polylines (k, 3) m, oldest point first, of at most `limit` of the tracked particles
        (those with two points or more)."""
        order = (self.head - 1 - np.arange(self.length)[::-1]) % self.length
        pos = self.pos[order]
        return [pos[self.length - f:, i] for i, f in enumerate(self.filled[:limit]) if f > 1]

    def marker(self, radius: float) -> MarkerSpec:
        return MarkerSpec('trails', LINE_LIST, self.segments(), (0.002 * radius, 0.0, 0.0),
                          (0.8, 0.8, 0.8, 0.5))

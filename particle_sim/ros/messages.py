"""Message conversions of the node: MarkerArrays, and validating an `~/inject_cloud` batch.

The hot messages are serialised straight to CDR bytes from numpy (`recording.cdr`; the live
PointCloud2 is `recording.point_cloud`): rclpy publishes bytes as a serialized message, and the
MCAP recorder stores the same bytes. Nothing here loops over points in Python.

Display choices (markers are for eyes; the cloud carries the physics):

- Particle spheres: one SPHERE_LIST (ns 'particles', id 0), at most `markers.max_particles`
  sampled evenly over the live set, coloured by diameter on the fixed log colour map of
  `recording.display` (1-100 um, as in the Rerun recording), drawn `SPHERE_SCALE` of the
  chamber radius wide (a 25 um particle is invisible at true size in a 0.1 m chamber).
- Trails: one LINE_LIST (ns 'trails', id 0) of the last `trail_length` positions of at most
  `display.MAX_TRAILS` particles (50-point trails of 5000 would be 12 MB per message).
- Wall impacts: one SPHERE_LIST (ns 'wall_impacts', id 0) of the most recent impacts, capped at
  `markers.max_particles`.
- Hot spots: one CUBE_LIST (ns 'hot_spots', id 0) of the wall bins hit so far (the node's
  hot-spot map, engine.hot_spots), on the chamber surface, coloured by impact energy per area
  (log scale over the map's range).
- Chamber (`~/chamber`, latched): the wireframe of `display.chamber_polylines` as one LINE_LIST
  (ns 'chamber', id 0), preceded by a DELETEALL so the latched array also clears a viewer after
  a reset.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..recording.cdr import CdrWriter
from ..recording.display import (
    Trails,
    chamber_polylines,
    diameter_colours,
    heat_colours,
    sample_evenly,
)
from ..recording.point_cloud import CloudError, cloud_to_arrays

# visualization_msgs/Marker types and actions
LINE_LIST, CUBE_LIST, SPHERE_LIST = 5, 6, 7
ADD, DELETEALL = 0, 3
SPHERE_SCALE = 0.02  # sphere diameter / chamber radius
HOT_SPOT_SCALE = 0.04  # hot-spot cube edge / chamber radius
_IDENTITY_POSE = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)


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


def _segments(polyline: np.ndarray) -> np.ndarray:
    """LINE_LIST endpoints (2 (k - 1), 3) of a polyline (k, 3)."""
    return np.stack([polyline[:-1], polyline[1:]], axis=1).reshape(-1, 3)


def chamber_outline(radius: float, length: float) -> list[MarkerSpec]:
    """DELETEALL, then the chamber wireframe (m) as one LINE_LIST."""
    lines = np.concatenate([_segments(p) for p in chamber_polylines(radius, length)])
    width = 0.005 * radius
    return [delete_all(),
            MarkerSpec('chamber', LINE_LIST, lines, (width, 0.0, 0.0), (0.63, 0.63, 0.67, 0.6))]


def delete_all() -> MarkerSpec:
    return MarkerSpec('', SPHERE_LIST, np.zeros((0, 3)), (1.0, 1.0, 1.0), action=DELETEALL)


def trail_marker(trails: Trails, radius: float) -> MarkerSpec:
    """The trails as one LINE_LIST (ns 'trails'), drawn 0.002 of the chamber radius (m) wide."""
    return MarkerSpec('trails', LINE_LIST, trails.segments(), (0.002 * radius, 0.0, 0.0),
                      (0.8, 0.8, 0.8, 0.5))


def static_transform(parent_frame: str, frame_id: str) -> Any:
    """The identity geometry_msgs/TransformStamped parent_frame -> frame_id, stamped 0 (a
    static transform holds at every time)."""
    from geometry_msgs.msg import TransformStamped

    t = TransformStamped()
    t.header.frame_id = parent_frame
    t.child_frame_id = frame_id
    t.transform.rotation.w = 1.0
    return t

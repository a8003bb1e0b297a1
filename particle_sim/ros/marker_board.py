"""What `~/markers` draws (no ROS): live particle spheres, trails, wall impacts, the fates of
the last FATE_MARKER_S seconds and the hot-spot map, as the CDR bytes of one MarkerArray
(`messages`)."""

from __future__ import annotations

import time

import numpy as np

from ..engine.events import REBOUND_EVENT, EventBatch
from ..engine.particles import ParticleSet
from ..engine.stepper import INVALID, WALL
from ..recording.display import Trails
from . import messages

# Wall-clock seconds a particle's end point stays in the `fates` markers, so that a particle that
# ends within its first tick (never in a published cloud) is still seen where it went.
FATE_MARKER_S = 1.0


class MarkerBoard:
    """Markers of one chamber of `radius` (m), drawn in `frame_id`."""

    def __init__(self, radius: float, frame_id: str, trail_length: int) -> None:
        self.radius = radius
        self.frame_id = frame_id
        self.clear(trail_length)

    def clear(self, trail_length: int) -> None:
        """Forget every particle (a reset or clear, or a new trail length)."""
        self.trails = Trails(trail_length)
        self._impacts = np.zeros((0, 3))
        self._impact_diameters = np.zeros(0)
        self._fates: list[tuple[float, np.ndarray, np.ndarray]] = []  # wall s, (k, 3), (k,)

    def frame(self, ps: ParticleSet) -> None:
        """The live particles of a tick, for the trails."""
        self.trails.update(ps.ids[:ps.n], ps.state[:3, :ps.n])

    def events(self, batch: EventBatch, cap: int) -> None:
        """The fates of an advance (not its rebounds); the newest `cap` wall impacts are
        kept."""
        ended = (batch.kind != INVALID) & (batch.kind != REBOUND_EVENT)
        if ended.any():
            self._fates.append((time.monotonic(), batch.state[ended, :3], batch.diameter[ended]))
        wall = batch.kind == WALL
        if wall.any():
            self._impacts = np.concatenate([self._impacts, batch.state[wall, :3]])[-cap:]
            self._impact_diameters = np.concatenate(
                [self._impact_diameters, batch.diameter[wall]])[-cap:]

    def markers(self, ps: ParticleSet, cap: int, stamp_ns: int,
                hot_spots: tuple[np.ndarray, np.ndarray]) -> bytes:
        """The MarkerArray now: at most `cap` spheres per namespace, and the hot-spot map's
        cells (points (k, 3) m, impact energy per area (k,) J/m^2)."""
        now = time.monotonic()
        self._fates = [f for f in self._fates if now - f[0] <= FATE_MARKER_S]
        ended = [f[1] for f in self._fates] or [np.zeros((0, 3))]
        ended_d = [f[2] for f in self._fates] or [np.zeros(0)]
        specs = [messages.sphere_list('particles', ps.state[:3, :ps.n].T, ps.diameter[:ps.n],
                                      cap, self.radius),
                 messages.sphere_list('wall_impacts', self._impacts, self._impact_diameters,
                                      cap, self.radius),
                 messages.sphere_list('fates', np.concatenate(ended), np.concatenate(ended_d),
                                      cap, self.radius),
                 messages.hot_spot_cubes(*hot_spots, self.radius)]
        if self.trails.length > 1:
            specs.append(messages.trail_marker(self.trails, self.radius))
        return messages.marker_array(specs, stamp_ns, self.frame_id)

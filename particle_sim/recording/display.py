"""What a viewer draws, independent of the viewer: the diameter colour map, the chamber
wireframe, trail buffers and even sampling. Used by the RViz markers (`ros.messages`) and the
Rerun recording (`recording.rerun_recorder`), so both show the same colours and outline. Neither
ROS nor Rerun is imported here.

Colour: diameter on a log10 viridis map fixed from 1 um (dark) to 100 um (yellow), so a colour
means the same size in every frame, every run and every viewer; the hot-spot maps' impact
energy on a log10 inferno map over the map's own range.
"""

from __future__ import annotations

import numpy as np

__all__ = ["D_RANGE", "MAX_TRAILS", "Trails", "chamber_polylines", "diameter_colours",
           "heat_colours", "log_scale", "sample_evenly"]

D_RANGE = (1e-6, 1e-4)  # m, ends of the colour and size scales
_VIRIDIS = np.array(
    [
        (68, 1, 84), (71, 44, 122), (59, 81, 139), (44, 113, 142), (33, 144, 141),
        (39, 173, 129), (92, 200, 99), (170, 220, 50), (253, 231, 37),
    ],
    dtype=float,
)  # fmt: skip
_INFERNO = np.array(
    [(0, 0, 4), (40, 11, 84), (101, 21, 110), (159, 42, 99), (212, 72, 66), (245, 125, 21),
     (250, 193, 39), (252, 255, 164)],
    dtype=float,
)  # fmt: skip
MAX_TRAILS = 200  # particles a trail buffer tracks by default


def log_scale(diameters: np.ndarray) -> np.ndarray:
    """Diameter (m) -> 0..1 on the fixed log10 scale D_RANGE."""
    lo, hi = np.log10(D_RANGE)
    d = np.clip(np.asarray(diameters, dtype=float), *D_RANGE)
    return (np.log10(d) - lo) / (hi - lo)


def _palette(fraction: np.ndarray, table: np.ndarray) -> np.ndarray:
    """RGB (N, 3) uint8 interpolated in `table` (K, 3) at fractions 0..1."""
    s = np.asarray(fraction, dtype=float) * (len(table) - 1)
    i = np.minimum(s.astype(int), len(table) - 2)
    f = (s - i)[:, None]
    lower, upper = table[i], table[i + 1]  # (1 - f) lower + f upper, without temporaries
    lower *= 1 - f
    upper *= f
    lower += upper
    return np.rint(lower, out=lower).astype(np.uint8)


def diameter_colours(diameters: np.ndarray) -> np.ndarray:
    """RGB (N, 3) uint8 for diameters (m): viridis on log10 D over D_RANGE (1-100 um)."""
    return _palette(log_scale(diameters), _VIRIDIS)


def heat_colours(values: np.ndarray) -> np.ndarray:
    """RGB (N, 3) uint8 for positive values: inferno on log10 over their own range."""
    logs = np.log10(np.asarray(values, dtype=float))
    if len(logs) == 0:
        return np.zeros((0, 3), np.uint8)
    span = logs.max() - logs.min()
    return _palette((logs - logs.min()) / span if span > 0 else np.ones(len(logs)), _INFERNO)


def sample_evenly(n: int, cap: int) -> np.ndarray:
    """At most `cap` indices spread evenly over range(n)."""
    if n <= cap:
        return np.arange(n)
    return np.arange(cap) * n // cap


def chamber_polylines(radius: float, length: float, rings: int = 4,
                      generators: int = 8) -> list[np.ndarray]:
    """The chamber wireframe (m, chamber frame) as polylines (k, 3): `rings` + 1 circles from
    the headwall (z = 0) to z = L, `generators` straight lines along the wall, and the axis."""
    theta = np.linspace(0.0, 2.0 * np.pi, 73)
    circle = np.column_stack([radius * np.cos(theta), radius * np.sin(theta)])
    lines = [np.column_stack([circle, np.full(len(theta), z)])
             for z in np.linspace(0.0, length, rings + 1)]
    for phi in np.linspace(0.0, 2.0 * np.pi, generators, endpoint=False):
        x, y = radius * np.cos(phi), radius * np.sin(phi)
        lines.append(np.array([[x, y, 0.0], [x, y, length]]))
    lines.append(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, length]]))
    return lines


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
        """Append the current positions (3, n) m of the live particles (ids sorted ascending,
        as the engine keeps them and a recorded cloud holds them)."""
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
        """(2 s, 3) LINE_LIST endpoints joining consecutive stored positions, m: age 1 (the
        newest segment) of every tracked particle first, then age 2, ...; older point first."""
        back = self.pos[(self.head - 1 - np.arange(self.length)) % self.length]  # newest first
        pairs = np.empty((max(self.length - 1, 0), back.shape[1], 2, 3))
        pairs[:, :, 0] = back[1:]
        pairs[:, :, 1] = back[:-1]
        valid = self.filled[None, :] > np.arange(1, self.length)[:, None]
        return np.compress(valid.ravel(), pairs.reshape(-1, 6), axis=0).reshape(-1, 3)

    def strips(self, limit: int) -> list[np.ndarray]:
        """Polylines (k, 3) m, oldest point first, of at most `limit` of the tracked particles
        (those with two points or more)."""
        order = (self.head - 1 - np.arange(self.length)[::-1]) % self.length
        pos = self.pos[order]
        return [pos[self.length - f:, i] for i, f in enumerate(self.filled[:limit]) if f > 1]

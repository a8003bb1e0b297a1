"""The particle set: a structure of arrays with the live particles packed in [0, n)."""

from __future__ import annotations

import numpy as np
from numba import literal_unroll, njit

from .stepper import MEMO_SIZE

MAX_LABELS = 4096  # distinct labels held at once; labels of particles gone are then forgotten


class CapacityError(ValueError):
    """Adding particles would exceed a cap; `field` names what ('count' or 'label')."""

    def __init__(self, message: str, field: str = 'count'):
        super().__init__(message)
        self.field = field


class ParticleSet:
    """Live particles. `state` (6, capacity): x, y, z (m), vx, vy, vz (m/s); `diameter` (m),
    `density` (kg/m^3), `ids` (uint32, unique per run), `label` (int32 index into `labels`),
    `t_injected` (s); the tracer's per-particle state: `step` (s, the next step; 0 = not yet
    started), `error` (the last accepted error norm), `steps` and `rejected` (accepted and
    rejected steps so far), `rebounds` (wall rebounds so far), and its memory of the last step
    between advances (`memo`, rows of `stepper.MEMO_SIZE`; `lead`, s: how far past the state's
    time that step reaches, < 0 for none: a new particle, or one to start afresh from
    `state`). Only the first `n` columns (rows of `memo`) are live."""

    _PER_PARTICLE = {'diameter': (np.float64, ()), 'density': (np.float64, ()),
                     'ids': (np.uint32, ()), 'label': (np.int32, ()),
                     't_injected': (np.float64, ()), 'step': (np.float64, ()),
                     'error': (np.float64, ()), 'steps': (np.int64, ()),
                     'rejected': (np.int64, ()), 'rebounds': (np.int64, ()),
                     'lead': (np.float64, ()), 'memo': (np.float64, (MEMO_SIZE,))}

    def __init__(self, max_particles: int, capacity: int = 1024):
        self.max_particles = int(max_particles)
        self.n = 0
        self.next_id = 0
        self.labels: list[str] = []
        self._label_index: dict[str, int] = {}
        self._allocate(min(capacity, self.max_particles))

    def _allocate(self, capacity: int) -> None:
        old = getattr(self, 'state', None)
        n = self.n
        state = np.zeros((6, capacity))
        fresh = {name: np.zeros((capacity,) + shape, dtype)
                 for name, (dtype, shape) in self._PER_PARTICLE.items()}
        if old is not None:
            state[:, :n] = self.state[:, :n]
            for name, arr in fresh.items():
                arr[:n] = getattr(self, name)[:n]
        self.state = state
        for name, arr in fresh.items():
            setattr(self, name, arr)

    def label_id(self, label: str) -> int:
        """Index of `label` in the label table, adding it if new (a full table first forgets
        the labels no live particle carries)."""
        index = self._label_index.get(label)
        if index is None:
            if len(self.labels) >= MAX_LABELS:
                self._forget_unused_labels()
            index = self._label_index[label] = len(self.labels)
            self.labels.append(label)
        return index

    def _forget_unused_labels(self) -> None:
        used, remap = np.unique(self.label[:self.n], return_inverse=True)
        if len(used) >= MAX_LABELS:
            raise CapacityError(f'{len(used)} distinct labels are live (at most {MAX_LABELS})',
                                field='label')
        self.labels = [self.labels[i] for i in used]
        self._label_index = {name: i for i, name in enumerate(self.labels)}
        self.label[:self.n] = remap

    def add(self, positions: np.ndarray, velocities: np.ndarray, diameters: np.ndarray,
            densities: np.ndarray, label: str, t: float) -> np.ndarray:
        """Append particles ((k,3) m, (k,3) m/s, (k,) m, (k,) kg/m^3); returns their ids."""
        k = len(diameters)
        if self.n + k > self.max_particles:
            raise CapacityError(f'{k} particles would exceed the cap of {self.max_particles} '
                                f'live particles ({self.n} live)')
        if self.n + k > self.state.shape[1]:
            self._allocate(min(self.max_particles, max(2 * self.state.shape[1], self.n + k)))
        sl = slice(self.n, self.n + k)
        self.state[:3, sl] = np.asarray(positions, float).T
        self.state[3:, sl] = np.asarray(velocities, float).T
        self.diameter[sl] = diameters
        self.density[sl] = densities
        ids = np.arange(self.next_id, self.next_id + k, dtype=np.uint32)
        self.ids[sl] = ids
        self.label[sl] = self.label_id(label)
        self.t_injected[sl] = t
        for arr in (self.step, self.error, self.steps, self.rejected, self.rebounds):
            arr[sl] = 0
        self.lead[sl] = -1.0
        self.n += k
        self.next_id += k
        return ids

    def remove(self, gone: np.ndarray) -> None:
        """Drop the live particles where the boolean mask `gone` (length n) is true; the rest
        keep their order. In place: a node removes a few of its particles most ticks, and a
        copy of every array (472 bytes a particle of them the tracer's memory) cost ~2 ms a tick
        at 20 000. One call for every array (`state` by its rows, each a contiguous stream)."""
        rows = (*self.state, *(getattr(self, name) for name in self._PER_PARTICLE))
        self.n = _compact(rows, gone, self.n)

    def forget_steps(self) -> None:
        """Every live particle starts its next advance afresh from `state` (after a change of
        the physics, whose remembered steps no longer hold)."""
        self.lead[:self.n] = -1.0

    def clear(self) -> None:
        """Remove every particle (ids keep counting up)."""
        self.n = 0

    @property
    def positions(self) -> np.ndarray:
        """(n, 3) view-free copy of the live positions, m."""
        return self.state[:3, :self.n].T.copy()

    @property
    def velocities(self) -> np.ndarray:
        return self.state[3:, :self.n].T.copy()


@njit(cache=True)
def _compact(arrays, gone, n):
    """Move the rows [:n] of each of `arrays` (a tuple; rows along the first axis) where `gone`
    is false to the front, in order, in place; their count."""
    m = n
    for arr in literal_unroll(arrays):
        m = _compact_one(arr, gone, n)
    return m


@njit(cache=True)
def _compact_one(arr, gone, n):
    """`_compact` of one array."""
    m = 0
    for j in range(n):
        if not gone[j]:
            if m != j:
                arr[m] = arr[j]
            m += 1
    return m

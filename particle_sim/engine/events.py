"""Particle events (wall impact, headwall contact, exit, invalid) as batches of arrays."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .stepper import EXIT, HEADWALL, INVALID, WALL

EVENT_TYPES = {WALL: 'wall_impact', HEADWALL: 'headwall', EXIT: 'exit', INVALID: 'invalid'}


@dataclass
class EventBatch:
    """Events of one advance: `kind` (stepper status codes), `ids`, `t` (s), `state` (k, 6) SI
    at the event, `diameter` (m), `label` (str per event); `radius`, `length` of the chamber (m)
    for the nondimensional columns; `steps` and `rejected`: the tracer's accepted and rejected
    steps of each particle over its life."""

    kind: np.ndarray
    ids: np.ndarray
    t: np.ndarray
    state: np.ndarray
    diameter: np.ndarray
    density: np.ndarray
    label: list[str]
    radius: float
    length: float
    steps: np.ndarray
    rejected: np.ndarray

    def __len__(self) -> int:
        return len(self.ids)

    @classmethod
    def empty(cls, radius: float, length: float) -> EventBatch:
        return cls(np.zeros(0, np.int8), np.zeros(0, np.uint32), np.zeros(0), np.zeros((0, 6)),
                   np.zeros(0), np.zeros(0), [], radius, length, np.zeros(0, np.int64),
                   np.zeros(0, np.int64))

    def count(self, kind: int) -> int:
        return int(np.count_nonzero(self.kind == kind))

    def counts(self) -> dict[str, int]:
        """Events by type name (every EVENT_TYPES name, zeros included)."""
        return {name: self.count(kind) for kind, name in EVENT_TYPES.items()}

    def to_dicts(self) -> list[dict]:
        """JSON-ready dicts with the SPEC §6 fields: type, id, t, x, y, z, r_over_a, z_over_a,
        diameter, label, steps (accepted tracer steps), plus vx, vy, vz (m/s), density (kg/m^3)
        and rejected (rejected tracer steps)."""
        a = self.radius
        r = np.hypot(self.state[:, 0], self.state[:, 1]) / a
        out = []
        for k in range(len(self.ids)):
            x, y, z, vx, vy, vz = (float(v) for v in self.state[k])
            out.append({
                'type': EVENT_TYPES[int(self.kind[k])], 'id': int(self.ids[k]),
                't': float(self.t[k]), 'x': x, 'y': y, 'z': z,
                'r_over_a': float(r[k]), 'z_over_a': z / a,
                'vx': vx, 'vy': vy, 'vz': vz,
                'diameter': float(self.diameter[k]), 'density': float(self.density[k]),
                'label': self.label[k],
                'steps': int(self.steps[k]), 'rejected': int(self.rejected[k]),
            })
        return out

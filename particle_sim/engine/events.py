"""Particle events (wall impact, headwall contact, rebound, exit, invalid) as batches of arrays.

A contact with the side wall or the headwall is an event: `wall_impact` or `headwall` when the
particle stays there (stick, or escape through an open boundary), `rebound` when it goes on
(engine.walls). Every contact event carries its impact record (`walls.impact_record`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .stepper import EXIT, HEADWALL, INVALID, WALL
from .walls import ESCAPE, GUARD_REASONS, NO_GUARD, REBOUND, STICK, impact_record

REBOUND_EVENT = 5  # event code beside the stepper's status codes (a particle that goes on)
EVENT_TYPES = {WALL: 'wall_impact', HEADWALL: 'headwall', EXIT: 'exit', INVALID: 'invalid',
               REBOUND_EVENT: 'rebound'}
BOUNDARIES = {WALL: 'side', HEADWALL: 'headwall'}
OUTCOMES = {STICK: 'stick', REBOUND: 'rebound', ESCAPE: 'escape'}
NO_OUTCOME = -1  # exit and invalid events
IMPACT_FIELDS = ('normal_speed', 'tangential_speed', 'impact_angle', 'kinetic_energy', 'mass')


@dataclass
class EventBatch:
    """Events of one advance, in time order: `kind` (EVENT_TYPES codes), `ids`, `t` (s),
    `state` (k, 6) SI at the event (the velocity before the wall acts), `diameter` (m),
    `density` (kg/m^3), `label` (str per event); `radius`, `length` of the chamber (m) for the
    nondimensional columns; `steps` and `rejected`: the tracer's accepted and rejected steps of
    the particle so far. Contacts: `boundary` (WALL or HEADWALL; the kind for other events),
    `outcome` (walls.STICK | REBOUND | ESCAPE, NO_OUTCOME for exit and invalid), `guard`
    (walls.NO_GUARD or the Zeno guard's reason), `rebounds` (the particle's rebounds before
    this contact) and `velocity_after` (k, 3) m/s (a rebound's departure)."""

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
    boundary: np.ndarray
    outcome: np.ndarray
    guard: np.ndarray
    rebounds: np.ndarray
    velocity_after: np.ndarray

    def __len__(self) -> int:
        return len(self.ids)

    @classmethod
    def empty(cls, radius: float, length: float) -> EventBatch:
        i8, i64 = np.zeros(0, np.int8), np.zeros(0, np.int64)
        return cls(i8, np.zeros(0, np.uint32), np.zeros(0), np.zeros((0, 6)), np.zeros(0),
                   np.zeros(0), [], radius, length, i64, i64, i8, i8, i8, i64, np.zeros((0, 3)))

    def count(self, kind: int) -> int:
        return int(np.count_nonzero(self.kind == kind))

    def counts(self) -> dict[str, int]:
        """Events by type name (every EVENT_TYPES name, zeros included)."""
        return {name: self.count(kind) for kind, name in EVENT_TYPES.items()}

    @property
    def contact(self) -> np.ndarray:
        """Which events are wall contacts (side wall or headwall, any outcome)."""
        return self.outcome != NO_OUTCOME

    def impact_record(self) -> dict[str, np.ndarray]:
        """The impact record of every event (walls.impact_record; NaN where not a contact)."""
        on = self.contact
        record = impact_record(self.state[on, :3], self.state[on, 3:], self.diameter[on],
                               self.density[on], self.boundary[on] == HEADWALL)
        out = {name: np.full(len(self.ids), np.nan) for name in IMPACT_FIELDS}
        for name, values in record.items():
            out[name][on] = values
        return out

    def to_dicts(self) -> list[dict]:
        """JSON-ready dicts with the SPEC §6 fields: type, id, t, x, y, z, r_over_a, z_over_a,
        diameter, label, steps (accepted tracer steps), plus vx, vy, vz (m/s), density (kg/m^3)
        and rejected (rejected tracer steps); a contact adds boundary (side | headwall),
        outcome (stick | rebound | escape), rebounds, the impact record (IMPACT_FIELDS, SI),
        guard (max_rebounds | normal_speed) for a rebound the Zeno guard made a stick, and
        vx_after, vy_after, vz_after (m/s) for a rebound."""
        a = self.radius
        r = np.hypot(self.state[:, 0], self.state[:, 1]) / a
        record = self.impact_record()
        out = []
        for k in range(len(self.ids)):
            x, y, z, vx, vy, vz = (float(v) for v in self.state[k])
            event = {
                'type': EVENT_TYPES[int(self.kind[k])], 'id': int(self.ids[k]),
                't': float(self.t[k]), 'x': x, 'y': y, 'z': z,
                'r_over_a': float(r[k]), 'z_over_a': z / a,
                'vx': vx, 'vy': vy, 'vz': vz,
                'diameter': float(self.diameter[k]), 'density': float(self.density[k]),
                'label': self.label[k],
                'steps': int(self.steps[k]), 'rejected': int(self.rejected[k]),
            }
            outcome = int(self.outcome[k])
            if outcome != NO_OUTCOME:
                event.update(boundary=BOUNDARIES[int(self.boundary[k])],
                             outcome=OUTCOMES[outcome], rebounds=int(self.rebounds[k]),
                             **{name: float(record[name][k]) for name in IMPACT_FIELDS})
                if self.guard[k] != NO_GUARD:
                    event['guard'] = GUARD_REASONS[int(self.guard[k])]
                if outcome == REBOUND:
                    event.update(zip(('vx_after', 'vy_after', 'vz_after'),
                                     (float(v) for v in self.velocity_after[k]), strict=True))
            out.append(event)
        return out

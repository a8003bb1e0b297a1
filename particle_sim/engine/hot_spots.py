"""Hot spots: the deposited mass and the impact energy per wall area (SPEC §3, Walls).

The thesis asks of Figs. 5-4..5-9 where particles reach the wall; an erosion or slag engineer
asks how much lands where and how hard. Two maps accumulate the contacts of a run:

- the side wall (r = r_wall = wall_radius_ratio a), binned in z over [0, L]
  (`hot_spots.axial_bins`) and theta over [-pi, pi) (`hot_spots.azimuthal_bins`); a bin's area
  is r_wall dtheta dz;
- the headwall (z = 0), binned in r over [0, r_wall] (`hot_spots.radial_bins`) and theta; a
  bin's area is dtheta (r_hi^2 - r_lo^2) / 2.

A stick deposits the particle's mass; a stick or a rebound deposits its kinetic energy at
contact (the impact energy); an escape deposits nothing (the boundary is open). Each bin also
counts its impacts (sticks and rebounds). Contacts are binned by the particle centre's z or r
and theta (with surface contact, the centre is D/2 off the wall).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..physics.parameters import Scenario
from .events import EventBatch
from .stepper import HEADWALL, WALL
from .walls import ESCAPE, STICK

QUANTITIES = ('mass', 'energy', 'impacts')  # kg, J, count per bin
MAP_COLUMNS = ('wall', 'coordinate', 'low', 'high', 'theta_low', 'theta_high', 'area',
               'impacts', 'mass', 'energy', 'mass_per_area', 'energy_per_area')


@dataclass
class WallMap:
    """One wall's map: bins in a coordinate (`edges`, m: z for the side wall, r for the
    headwall) and theta (`theta_edges`, rad); `area` (m^2) and the sums (kg, J, count) per bin,
    shaped (len(edges) - 1, len(theta_edges) - 1)."""

    wall: str
    coordinate: str
    edges: np.ndarray
    theta_edges: np.ndarray
    area: np.ndarray
    sums: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in QUANTITIES:
            self.sums.setdefault(name, np.zeros(self.area.shape))

    def add(self, coordinate: np.ndarray, theta: np.ndarray, mass: np.ndarray,
            energy: np.ndarray) -> None:
        """Bin contacts at `coordinate` (m) and `theta` (rad) with the mass (kg) and energy (J)
        each deposits."""
        i = np.clip(np.searchsorted(self.edges, coordinate, side='right') - 1, 0,
                    len(self.edges) - 2)
        j = np.clip(np.searchsorted(self.theta_edges, theta, side='right') - 1, 0,
                    len(self.theta_edges) - 2)
        for name, values in (('mass', mass), ('energy', energy),
                             ('impacts', np.ones(len(i)))):
            np.add.at(self.sums[name], (i, j), values)

    def per_area(self, quantity: str) -> np.ndarray:
        """A sum per bin area: kg/m^2 (mass), J/m^2 (energy)."""
        return self.sums[quantity] / self.area

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Bin centres (coordinate m, theta rad), each shaped like `area`."""
        c = 0.5 * (self.edges[1:] + self.edges[:-1])
        t = 0.5 * (self.theta_edges[1:] + self.theta_edges[:-1])
        return np.meshgrid(c, t, indexing='ij')

    def rows(self) -> list[list]:
        """One row per bin in MAP_COLUMNS order."""
        mass, energy = self.per_area('mass'), self.per_area('energy')
        out = []
        for i in range(len(self.edges) - 1):
            for j in range(len(self.theta_edges) - 1):
                out.append([self.wall, self.coordinate, float(self.edges[i]),
                            float(self.edges[i + 1]), float(self.theta_edges[j]),
                            float(self.theta_edges[j + 1]), float(self.area[i, j]),
                            int(self.sums['impacts'][i, j]), float(self.sums['mass'][i, j]),
                            float(self.sums['energy'][i, j]), float(mass[i, j]),
                            float(energy[i, j])])
        return out


class HotSpotMap:
    """The side-wall and headwall maps of one chamber (`side`, `headwall`: WallMap)."""

    def __init__(self, wall_radius: float, length: float, axial_bins: int, radial_bins: int,
                 azimuthal_bins: int):
        self.wall_radius = wall_radius
        theta = np.linspace(-math.pi, math.pi, azimuthal_bins + 1)
        dtheta = np.diff(theta)
        z = np.linspace(0.0, length, axial_bins + 1)
        r = np.linspace(0.0, wall_radius, radial_bins + 1)
        self.side = WallMap('side', 'z', z, theta, wall_radius * np.outer(np.diff(z), dtheta))
        self.headwall = WallMap('headwall', 'r', r, theta,
                                0.5 * np.outer(np.diff(r**2), dtheta))

    @classmethod
    def for_scenario(cls, sc: Scenario) -> HotSpotMap:
        p = sc.params
        return cls(p['wall_radius_ratio'] * sc.radius, sc.length, p['hot_spots.axial_bins'],
                   p['hot_spots.radial_bins'], p['hot_spots.azimuthal_bins'])

    def add(self, batch: EventBatch) -> None:
        """Accumulate the contacts of an event batch (escapes deposit nothing)."""
        hit = batch.contact & (batch.outcome != ESCAPE)
        if not hit.any():
            return
        record = batch.impact_record()
        x, y, z = batch.state[hit, 0], batch.state[hit, 1], batch.state[hit, 2]
        theta = np.arctan2(y, x)
        mass = np.where(batch.outcome[hit] == STICK, record['mass'][hit], 0.0)
        energy = record['kinetic_energy'][hit]
        boundary = batch.boundary[hit]
        for wall, code, coordinate in ((self.side, WALL, z),
                                       (self.headwall, HEADWALL, np.hypot(x, y))):
            on = boundary == code
            wall.add(coordinate[on], theta[on], mass[on], energy[on])

    @property
    def walls(self) -> tuple[WallMap, WallMap]:
        return self.side, self.headwall

    def total(self, quantity: str) -> float:
        """A sum over both walls: kg (mass), J (energy), count (impacts)."""
        return float(sum(w.sums[quantity].sum() for w in self.walls))

    def rows(self) -> list[list]:
        """Every bin of both maps, MAP_COLUMNS order (the hot-spots CSV)."""
        return self.side.rows() + self.headwall.rows()

    def surface_cells(self, quantity: str) -> tuple[np.ndarray, np.ndarray]:
        """The bins that hold something, as points on the chamber surface (k, 3) m (bin
        centres: side wall at r_wall, headwall at z = 0) and their value per area."""
        points, values = [], []
        z, t = self.side.centres()
        points.append(np.column_stack([self.wall_radius * np.cos(t.ravel()),
                                       self.wall_radius * np.sin(t.ravel()), z.ravel()]))
        values.append(self.side.per_area(quantity).ravel())
        r, t = self.headwall.centres()
        points.append(np.column_stack([r.ravel() * np.cos(t.ravel()),
                                       r.ravel() * np.sin(t.ravel()), np.zeros(r.size)]))
        values.append(self.headwall.per_area(quantity).ravel())
        p, v = np.concatenate(points), np.concatenate(values)
        keep = v > 0.0
        return p[keep], v[keep]

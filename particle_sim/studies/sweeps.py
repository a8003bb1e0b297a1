"""Particle sweeps: many particles of one chamber case in one Simulation, summarised per particle.

A sweep injects every combination of start radius, diameter, density ratio and initial velocity
at one axial station, tracks them together (`common.track`) and returns one row per particle:
its parameters, its fate, the maximum r/a and z/a it reached, and where it ended. Results are
cached, so the figures that share a sweep (thesis Figs 5-4..5-9, 4-5..4-7) compute it once.
"""

from __future__ import annotations

import itertools
import math
from functools import lru_cache

import numpy as np

from ..engine.simulation import Simulation
from .common import Tracks, start_points, track


@lru_cache(maxsize=64)
def run_sweep(sc_key: tuple, r0: tuple, z0: float, diameters: tuple, density_ratios: tuple,
              axial_velocities: tuple, dt_out: float, t_end: float) -> tuple[list[dict], Tracks]:
    """Rows and tracks for every (r0, D, delta, v0) combination, started at z/a = z0.

    `sc_key`: (builder, overrides) with builder a scenario function of `common` and overrides a
    tuple of (name, value) (the BV sweeps set wall_radius_ratio = 0.99 there, so the engine's
    wall_impact event marks "reaching the wall"); `axial_velocities` (m/s): None = start with
    the gas velocity, else the particle starts with velocity (0, 0, v0). dt_out, t_end in flow
    times (a / velocity)."""
    builder, overrides = sc_key
    sc = builder(**dict(overrides))
    combos = list(itertools.product(r0, diameters, density_ratios, axial_velocities))
    r = np.array([c[0] for c in combos])
    points = start_points(sc, r, z0)
    sim = Simulation(sc)
    gas = sim.gas_velocity(points)
    vel = np.array([g if c[3] is None else (0.0, 0.0, c[3]) for c, g in zip(combos, gas,
                                                                            strict=True)])
    ids = sim.add_particles(points, vel, np.array([c[1] for c in combos]),
                            np.array([sc.particle_density(c[2]) for c in combos]))
    tracks = track(sim, dt_out * sc.flow_time(), t_end * sc.flow_time())
    rows = []
    for i, (r_start, d, delta, v0) in zip(ids, combos, strict=True):
        i = int(i)
        final_r, final_z = tracks.final(i)
        rows.append({
            'r0_over_a': r_start, 'diameter_um': round(d * 1e6, 6), 'density_ratio': delta,
            'v0_m_s': 'gas' if v0 is None else v0, 'fate': tracks.fate[i],
            # rounded to 1e-10: the located wall event lies at r = 0.99 a to ~1 ulp
            'max_r_over_a': round(tracks.max_radius(i), 10),
            'max_z_over_a': tracks.max_axial(i),
            'z_at_wall_over_a': (tracks.final(i)[1] if tracks.fate[i] == 'wall_impact'
                                 else math.nan),
            'final_r_over_a': final_r, 'final_z_over_a': final_z, 'id': i,
        })
    return rows, tracks


def select(rows: list[dict], **match) -> list[dict]:
    """Rows whose fields equal `match`, sorted by diameter."""
    out = [row for row in rows if all(row[k] == v for k, v in match.items())]
    return sorted(out, key=lambda row: row['diameter_um'])


def threshold_diameter(rows: list[dict]) -> float:
    """Smallest diameter (um) of `rows` from which on every larger particle hits the wall
    (fate 'wall_impact', at r = wall_radius_ratio a; nan if the largest does not)."""
    rows = sorted(rows, key=lambda row: row['diameter_um'])
    reach = [row['fate'] == 'wall_impact' for row in rows]
    if not reach or not reach[-1]:
        return float('nan')
    k = len(reach)
    while k > 0 and reach[k - 1]:
        k -= 1
    return rows[k]['diameter_um']

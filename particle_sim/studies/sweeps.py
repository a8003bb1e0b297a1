"""Particle sweeps: many particles of one chamber case in one Simulation, summarised per particle.

A sweep injects every combination of start radius, diameter, density ratio and initial velocity
at one axial station, tracks them together (`common.track`) and returns one row per particle:
its parameters, its fate, the maximum r/a and z/a it reached, and where it ended. Results are
cached, so the figures that share a sweep (thesis Figs 5-4..5-9, 4-5..4-7) compute it once.
`critical_diameters` refines a sweep's grid threshold by bisection (engine.critical_diameter).
"""

from __future__ import annotations

import itertools
import math
from functools import lru_cache

import numpy as np

from ..engine.critical_diameter import Bracket, Start, bisect
from ..engine.simulation import Simulation
from ..physics.parameters import Scenario
from .common import Tracks, start_points, track

CRITICAL_PRECISION = 0.1e-6  # m: the bisection's final bracket width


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


def critical_diameters(sc: Scenario, groups: list[list[dict]], z0: float, t_end: float,
                       precision: float = CRITICAL_PRECISION) -> list[float]:
    """The critical diameter (um) of each group of `run_sweep` rows (one start radius, density
    ratio and start velocity per group, all in chamber `sc`): the smallest diameter found to reach
    the wall by bisection to `precision` (m) inside the grid's bracket (the grid diameter below
    `threshold_diameter`, and that one), every group's midpoints in one Simulation per round;
    nan where the grid gives no bracket. t_end in flow times, as in run_sweep."""
    starts, brackets, where = [], [], []
    sim = Simulation(sc)
    for k, rows in enumerate(groups):
        upper = threshold_diameter(rows)
        below = [row['diameter_um'] for row in rows if row['diameter_um'] < upper]
        if math.isnan(upper) or not below:
            continue
        first = rows[0]
        point = start_points(sc, np.array([first['r0_over_a']]), z0)
        v0 = first['v0_m_s']
        velocity = sim.gas_velocity(point)[0] if v0 == 'gas' else (0.0, 0.0, v0)
        starts.append(Start(tuple(point[0].tolist()), tuple(map(float, velocity)),
                            sc.particle_density(first['density_ratio'])))
        brackets.append(Bracket(max(below) * 1e-6, upper * 1e-6, 0))
        where.append(k)
    out = [math.nan] * len(groups)
    for k, b in zip(where, bisect(sc, starts, brackets, precision, t_end * sc.flow_time()),
                    strict=True):
        out[k] = round(b.upper * 1e6, 4)
    return out

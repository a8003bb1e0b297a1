"""Turning a parsed injection request into particles: positions, velocities, sizes, densities.

Jitter is uniform over the full `spread` width centred on `position`, in the position's own
coordinates (r/a, theta, z/a or x, y, z); the random stream is the simulation's seeded generator,
so a run is reproducible from its seed and its requests.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..physics.parameters import Scenario
from .request import InjectionRequest


def _jitter(rng: np.random.Generator, centre: float, width: float, k: int) -> np.ndarray:
    if width == 0.0:
        return np.full(k, centre)
    return centre + width * (rng.random(k) - 0.5)


def sample_positions(req: InjectionRequest, sc: Scenario, rng: np.random.Generator) -> np.ndarray:
    """(count, 3) positions in m in the chamber frame."""
    k, pos, spread = req.count, req.position, req.spread
    a = sc.radius
    if pos.frame == 'cylindrical':
        r = np.abs(_jitter(rng, pos.r_over_a, spread.r_over_a, k)) * a
        theta = _jitter(rng, pos.theta, spread.theta, k)
        z = _jitter(rng, pos.z_over_a, spread.z_over_a, k) * a
        return np.column_stack([r * np.cos(theta), r * np.sin(theta), z])
    return np.column_stack([_jitter(rng, pos.x, spread.x, k), _jitter(rng, pos.y, spread.y, k),
                            _jitter(rng, pos.z, spread.z, k)])


def sample_diameters(req: InjectionRequest, rng: np.random.Generator) -> np.ndarray:
    """(count,) diameters in m: fixed, uniform or log-uniform in [min, max], or a cycled list."""
    spec, k = req.diameter, req.count
    if spec.kind == 'fixed':
        return np.full(k, spec.value)
    if spec.kind == 'list':
        return np.resize(np.asarray(spec.values, float), k)
    if spec.distribution == 'log-uniform':
        return np.exp(rng.uniform(np.log(spec.min), np.log(spec.max), k))
    return rng.uniform(spec.min, spec.max, k)


def sample_request(req: InjectionRequest, sc: Scenario, rng: np.random.Generator,
                   gas_velocity: Callable[[np.ndarray], np.ndarray]
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Positions (m), velocities (m/s), diameters (m) and densities (kg/m^3) of a request."""
    positions = sample_positions(req, sc, rng)
    diameters = sample_diameters(req, rng)
    if req.density is not None:
        density = req.density
    else:
        ratio = req.density_ratio if req.density_ratio is not None \
            else sc['particle.density_ratio']
        density = sc.particle_density(ratio)
    vel = req.velocity
    if vel.kind == 'fluid':
        velocities = gas_velocity(positions)
    else:  # 'vector' or 'axial' (v = (0, 0, w))
        velocities = np.tile(vel.vector, (req.count, 1))
    return positions, velocities, diameters, np.full(req.count, density)

"""What a wall does to a particle that touches it: one model per boundary (SPEC §3, Walls).

After OpenFOAM's `standardWallInteraction` / `localInteraction`: the side wall and the
headwall each have a model (`walls.side.model`, `walls.headwall.model`); the exit plane always
lets the particle out. Each model is a small function of the state at contact, the velocity v
(m/s) and the wall's outward unit normal n:

- stick: the particle stays where it touched (removed from the flow; its mass is deposited
  there: the thesis's "reaching the wall");
- escape: the boundary is open, the particle leaves through it (removed; nothing deposited);
- rebound: v' = (1 - mu) v_t - e v_n n, with v_n = v . n and v_t = v - v_n n: the normal
  velocity reversed and scaled by the restitution e, the tangential one scaled by 1 - mu (the
  friction), as OpenFOAM does.

Contact (`walls.contact`): by the centre (r = r_wall, z = 0; the thesis) or by the surface
(r = r_wall - D/2, z = D/2). A rebound becomes a stick (the Zeno guard) once the particle has
rebounded `walls.max_rebounds` times, or when the normal speed it would leave with, e v_n, is
below `tolerance` x the velocity scale of the tracer's error control for that particle (max(U,
lambda a), U or U_w the chamber's velocity scale, lambda the drag rate; 1 m/s in still gas
without drag; docs/TRACER.md): the error control does not resolve a slower departure, which
cannot be told from resting on the wall and would only come back at ever shorter steps.

The numba functions take the wall settings as one float64 array laid out by the slot names
below (`wall_settings` builds it from a scenario).
"""

from __future__ import annotations

import math

import numpy as np

from ..kernel_cache import tracer_jit
from ..physics.parameters import WALL_MODELS, WALLS, Scenario

STICK, REBOUND, ESCAPE = (WALL_MODELS.index(m) for m in ('stick', 'rebound', 'escape'))
# What became of a particle at a contact (the event's `outcome`): a model's name, and for a
# rebound stopped by the Zeno guard, stick with its reason.
NO_GUARD, GUARD_MAX_REBOUNDS, GUARD_NORMAL_SPEED = 0, 1, 2
GUARD_REASONS = {GUARD_MAX_REBOUNDS: 'max_rebounds', GUARD_NORMAL_SPEED: 'normal_speed'}

# Layout of the wall settings array: per wall (side, headwall) model code, restitution,
# friction; then the Zeno guard's count. (The contact, centre or surface, is the stepper's
# geometry, and so is the guard's speed scale.)
SIDE_MODEL, SIDE_RESTITUTION, SIDE_FRICTION, HEAD_MODEL, HEAD_RESTITUTION, HEAD_FRICTION, \
    MAX_REBOUNDS = range(7)
N_WALL_SETTINGS = 7


def wall_settings(sc: Scenario) -> np.ndarray:
    """The float64 settings array of the scenario's walls (layout above)."""
    p = sc.params
    w = np.zeros(N_WALL_SETTINGS)
    for wall, first in zip(WALLS, (SIDE_MODEL, HEAD_MODEL), strict=True):
        w[first] = WALL_MODELS.index(p[f'walls.{wall}.model'])
        w[first + 1] = p[f'walls.{wall}.restitution']
        w[first + 2] = p[f'walls.{wall}.friction']
    w[MAX_REBOUNDS] = p['walls.max_rebounds']
    return w


@tracer_jit
def rebounds_at(settings, headwall):
    """Whether the side wall (headwall False) or the headwall has the rebound model."""
    return settings[HEAD_MODEL if headwall else SIDE_MODEL] == REBOUND


@tracer_jit
def rebound_velocity(vx, vy, vz, nx, ny, nz, restitution, friction):
    """The rebound model: (1 - mu) v_t - e v_n n for v (m/s) at a wall of unit normal n."""
    vn = vx * nx + vy * ny + vz * nz
    k = 1.0 - friction
    return (k * (vx - vn * nx) - restitution * vn * nx,
            k * (vy - vn * ny) - restitution * vn * ny,
            k * (vz - vn * nz) - restitution * vn * nz)


@tracer_jit
def interact(settings, headwall, rebounds, min_speed, vx, vy, vz, nx, ny, nz):
    """The wall model of the side wall (headwall False) or the headwall at a contact with
    velocity v (m/s), outward normal n, after `rebounds` earlier rebounds of the particle, a
    departure slower than `min_speed` (m/s) counting as none: (model applied: STICK, REBOUND
    or ESCAPE; Zeno guard reason; velocity after (m/s))."""
    first = HEAD_MODEL if headwall else SIDE_MODEL
    model = int(settings[first])
    if model != REBOUND:
        return model, NO_GUARD, vx, vy, vz
    e = settings[first + 1]
    vn = vx * nx + vy * ny + vz * nz
    if rebounds >= settings[MAX_REBOUNDS]:
        return STICK, GUARD_MAX_REBOUNDS, vx, vy, vz
    if e * vn < min_speed:
        return STICK, GUARD_NORMAL_SPEED, vx, vy, vz
    ux, uy, uz = rebound_velocity(vx, vy, vz, nx, ny, nz, e, settings[first + 2])
    return REBOUND, NO_GUARD, ux, uy, uz


@tracer_jit
def side_normal(x, y):
    """Outward unit normal of the side wall at (x, y) (m): e_r (e_x on the axis)."""
    r = math.sqrt(x * x + y * y)
    if r == 0.0:
        return 1.0, 0.0, 0.0
    return x / r, y / r, 0.0


def impact_record(position: np.ndarray, velocity: np.ndarray, diameter: np.ndarray,
                  density: np.ndarray, headwall: np.ndarray) -> dict[str, np.ndarray]:
    """What erosion and deposition models need of contacts at positions (k,3) m with
    velocities (k,3) m/s (before the wall acts), diameters (k,) m, densities (k,) kg/m^3, at
    the headwall where `headwall` (k,) is true, else the side wall: `normal_speed` (m/s,
    towards the wall), `tangential_speed` (m/s), `impact_angle` (rad from the normal),
    `kinetic_energy` (J), `mass` (kg)."""
    r = np.hypot(position[:, 0], position[:, 1])
    safe = np.where(r > 0.0, r, 1.0)
    normal = np.where(headwall[:, None], [0.0, 0.0, -1.0],
                      np.column_stack([np.where(r > 0.0, position[:, 0] / safe, 1.0),
                                       position[:, 1] / safe, np.zeros(len(r))]))
    vn = np.einsum('ij,ij->i', velocity, normal)
    vt = np.linalg.norm(velocity - vn[:, None] * normal, axis=1)
    mass = density * np.pi * diameter**3 / 6.0
    return {'normal_speed': vn, 'tangential_speed': vt, 'impact_angle': np.arctan2(vt, vn),
            'kinetic_energy': 0.5 * mass * np.einsum('ij,ij->i', velocity, velocity),
            'mass': mass}

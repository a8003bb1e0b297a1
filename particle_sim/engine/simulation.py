"""The simulation: a scenario's flow, the particle set, the stepper and injection, on one clock."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from ..flows.axisymmetric import AxisymmetricFlow
from ..flows.bidirectional_vortex import BidirectionalVortex
from ..flows.solid_rocket_motor import SolidRocketMotor
from ..physics.forces import force_constants
from ..physics.parameters import Scenario, check_value, reconcile_contact
from . import stepper, walls
from .events import NO_OUTCOME, EventBatch
from .hot_spots import HotSpotMap
from .injection import sample_request
from .particles import ParticleSet
from .profile_table import tabulate
from .request import InjectionRequest, RequestDefaults

FLOW_KINDS = {'bv': stepper.KIND_BV, 'srm': stepper.KIND_SRM}


def make_flow(sc: Scenario) -> AxisymmetricFlow:
    """The scenario's nondimensional mean flow (thesis §3.1 or §3.2)."""
    p = sc.params
    if sc.kind == 'bv':
        return BidirectionalVortex(p['bv.kappa'], p['bv.vortex_reynolds'])
    return SolidRocketMotor(p['srm.epsilon'], p['srm.flow'])


def request_defaults(sc: Scenario) -> RequestDefaults:
    """Limits and defaults for parsing injection requests in the chamber of `sc`."""
    return RequestDefaults(
        diameter=sc['particle.diameter'], density_ratio=sc['particle.density_ratio'],
        max_count=sc['max_request_count'], chamber_radius=sc.radius,
        chamber_length_ratio=sc.length_ratio)


class Simulation:
    """Particles in one chamber flow, advanced on simulation time `t` (s). No ROS, no I/O."""

    def __init__(self, sc: Scenario, seed: int | None = None):
        self.scenario = sc
        self.seed = sc['seed'] if seed is None else seed
        self.t = 0.0
        self.particles = ParticleSet(sc['max_particles'])
        self._rng = np.random.default_rng(self.seed)
        self.accepted_steps = 0  # tracer steps of every particle so far
        self.rejected_steps = 0
        self._configure()
        self.hot_spots = HotSpotMap.for_scenario(sc)

    def _configure(self) -> None:
        sc = self.scenario
        p = sc.params
        self._kind = FLOW_KINDS[sc.kind]
        self.flow = make_flow(sc)
        self._prm = self.flow.params
        self._tab = tabulate(self.flow.profile, self._prm)
        self._c = force_constants(sc)
        g = np.zeros(stepper.N_GEOMETRY)
        g[stepper.RADIUS] = sc.radius
        g[stepper.VELOCITY] = sc.velocity_scale
        g[stepper.LENGTH] = sc.length
        g[stepper.SURFACE_CONTACT] = float(p['walls.contact'] == 'surface')
        g[stepper.WALL_RADIUS] = p['wall_radius_ratio'] * sc.radius
        g[stepper.MAX_STEP] = p['max_step']
        g[stepper.STEP_FRACTION] = p['step_fraction']
        g[stepper.TOLERANCE] = p['tolerance']
        self._g = g
        self._walls = walls.wall_settings(sc)
        self.particles.max_particles = p['max_particles']

    def update(self, changes: dict[str, Any]) -> None:
        """Change parameters at run time (validated; nothing changes if one is refused)."""
        params = dict(self.scenario.params)
        for name, value in changes.items():
            params[name] = check_value(name, value)
        sc = Scenario(reconcile_contact(params, changes))
        _ = sc.gas_density
        self.scenario = sc
        self._configure()

    def request_defaults(self) -> RequestDefaults:
        """Limits and defaults for parsing injection requests in this chamber."""
        return request_defaults(self.scenario)

    def inject(self, request: InjectionRequest) -> np.ndarray:
        """Add the particles of a parsed request at the current time; returns their ids."""
        pos, vel, dia, rho = sample_request(request, self.scenario, self._rng, self.gas_velocity)
        return self.particles.add(pos, vel, dia, rho, request.label, self.t)

    def add_particles(self, positions: np.ndarray, velocities: np.ndarray | None,
                      diameters: np.ndarray, densities: np.ndarray, label: str = '') -> np.ndarray:
        """Add particles directly: (k,3) m; velocities (k,3) m/s or None for the gas velocity."""
        positions = np.atleast_2d(np.asarray(positions, float))
        if velocities is None:
            velocities = self.gas_velocity(positions)
        k = len(positions)
        return self.particles.add(positions, np.broadcast_to(velocities, (k, 3)),
                                  np.broadcast_to(diameters, (k,)),
                                  np.broadcast_to(densities, (k,)), label, self.t)

    def gas_velocity(self, points: np.ndarray) -> np.ndarray:
        """Gas velocity (k,3) m/s at points (k,3) m."""
        pts = np.ascontiguousarray(np.atleast_2d(points).T, dtype=float)
        out = np.empty_like(pts)
        stepper.gas_velocity_kernel(self._kind, self._prm, self._tab, self._g, pts, out)
        return out.T

    def gas_sample(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Gas velocity (k,3) m/s, gradient (k,3,3) 1/s and Laplacian (k,3) 1/(m s) at (k,3) m."""
        a, u = self.scenario.radius, self.scenario.velocity_scale
        vel, grad, lap = self.flow.sample(np.atleast_2d(points) / a)
        return vel * u, grad * (u / a), lap * (u / a**2)

    def acceleration(self, positions: np.ndarray, velocities: np.ndarray,
                     diameters: np.ndarray, densities: np.ndarray) -> np.ndarray:
        """dv/dt (k,3) m/s^2 of particles at the given states, as the integrator sees it."""
        state = np.ascontiguousarray(np.hstack([np.atleast_2d(positions),
                                                np.atleast_2d(velocities)]).T, dtype=float)
        k = state.shape[1]
        out = np.empty((3, k))
        stepper.acceleration_kernel(self._kind, self._prm, self._tab, self._g, self._c, state,
                                    np.broadcast_to(np.asarray(diameters, float), (k,)).copy(),
                                    np.broadcast_to(np.asarray(densities, float), (k,)).copy(),
                                    out)
        return out.T

    def advance(self, dt: float) -> EventBatch:
        """Advance every live particle by dt (s); remove and return those that hit a boundary.
        `accepted_steps` and `rejected_steps` grow by the steps this took."""
        ps = self.particles
        n = ps.n
        status = np.zeros(n, np.int8)
        event_t = np.zeros(n)
        event_state = np.zeros((6, n))
        if n:
            before = int(ps.steps[:n].sum()), int(ps.rejected[:n].sum())
            stepper.advance_kernel(self._kind, self._prm, self._tab, self._g, self._c, ps.state,
                                   ps.diameter, ps.density, ps.step, ps.error, ps.steps,
                                   ps.rejected, n, float(dt), status, event_t, event_state)
            self.accepted_steps += int(ps.steps[:n].sum()) - before[0]
            self.rejected_steps += int(ps.rejected[:n].sum()) - before[1]
        done = status != stepper.ALIVE
        sc = self.scenario
        if not done.any():
            self.t += dt
            return EventBatch.empty(sc.radius, sc.length)
        idx = np.flatnonzero(done)
        idx = idx[np.argsort(event_t[idx], kind='stable')]
        kind = status[idx]
        outcome = np.full(len(idx), NO_OUTCOME, np.int8)
        for code, wall in ((stepper.WALL, 'side'), (stepper.HEADWALL, 'headwall')):
            outcome[kind == code] = walls.WALL_MODELS.index(sc[f'walls.{wall}.model'])
        batch = EventBatch(
            kind=kind, ids=ps.ids[idx].copy(), t=self.t + event_t[idx],
            state=event_state[:, idx].T.copy(), diameter=ps.diameter[idx].copy(),
            density=ps.density[idx].copy(),
            label=[ps.labels[j] for j in ps.label[idx]], radius=sc.radius, length=sc.length,
            steps=ps.steps[idx].copy(), rejected=ps.rejected[idx].copy(), boundary=kind,
            outcome=outcome, guard=np.zeros(len(idx), np.int8),
            rebounds=np.zeros(len(idx), np.int64), velocity_after=np.zeros((len(idx), 3)))
        ps.remove(done)
        self.t += dt
        self.hot_spots.add(batch)
        return batch

    def run(self, end: float, every: float, until_done: bool = False) -> Iterator[EventBatch]:
        """Advance in intervals of `every` (s) up to simulation time `end` (s), or with
        `until_done` until no particle is left first; yields each interval's events."""
        while self.t < end * (1 - 1e-12) and not (until_done and self.particles.n == 0):
            yield self.advance(min(every, end - self.t))

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) the tracer kernels now, on a throwaway copy,
        rather than in the first advance that has particles."""
        copy = Simulation(self.scenario)
        copy.add_particles(np.array([[0.0, 0.0, 0.5 * self.scenario.length]]), None,
                           self.scenario['particle.diameter'], 1000.0)
        copy.advance(1e-6)

    def clear(self) -> None:
        """Remove every particle; time goes on, and so do the hot-spot maps (what landed on
        the walls stays there)."""
        self.particles.clear()

    def reset(self) -> None:
        """Remove every particle, restart time at 0 and the random stream at the seed."""
        self.particles = ParticleSet(self.scenario['max_particles'])
        self._rng = np.random.default_rng(self.seed)
        self.t = 0.0
        self.accepted_steps = self.rejected_steps = 0
        self.hot_spots = HotSpotMap.for_scenario(self.scenario)

"""The simulation: a scenario's flow, the particle set, the stepper and injection, on one clock."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from typing import Any

import numba
import numpy as np

from ..flows.axisymmetric import AxisymmetricFlow
from ..flows.bidirectional_vortex import BidirectionalVortex
from ..flows.solid_rocket_motor import SolidRocketMotor
from ..physics.forces import force_constants
from ..physics.parameters import Scenario, check_value, reconcile_contact
from . import stepper, walls
from .events import NO_OUTCOME, REBOUND_EVENT, EventBatch
from .hot_spots import HotSpotMap
from .injection import sample_request
from .particles import ParticleSet
from .profile_table import tabulate
from .request import InjectionRequest, RequestDefaults

FLOW_KINDS = {'bv': stepper.KIND_BV, 'srm': stepper.KIND_SRM}
BOUNCE_SLOTS = 4  # rebounds a particle records per kernel pass before it pauses for the next
BOUNCE_FIELDS = 13  # a rebound's record (stepper._record_bounce)
# numba's workqueue layer runs one parallel kernel at a time per process (a second launch from
# another thread aborts it), and the advance kernel releases the GIL (the node advances on its
# engine thread, `ros.pacing`): every launch of a stepper kernel holds this lock.
KERNEL_LOCK = threading.Lock()
# Particles per task of the advance kernel's parallel loop: the threads take tasks as they free
# up, instead of a fixed share each, so a thread slowed by the rest of the process (the node's
# tick, the recording's writer) does not hold the advance back. In the node (10 000 of the mix,
# bench/tick_parts.py --run --division 0): faster than fixed shares in 10 of 13 alternations,
# by 6 % in the median ratio (BENCHMARKS.md).
ADVANCE_CHUNK = 32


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


class AdvanceArrays:
    """The stepper's per-advance arrays, kept between advances. Made afresh, a tick at 20 000
    particles allocates ~11 MB (the bounce records 9 MB of it) and writes ~1 MB of it; above the
    node's fixed mmap threshold (`ros.node_start`) each buffer is a new mapping whose written
    pages fault in again every tick. Each buffer grows (doubling) to the live count;
    `arrays(n, slots)` gives C-contiguous views of the first n particles, reset to what the
    kernel leaves unwritten (the outcome and guard of a fate off the walls; every entry when
    dt <= 0) or reads first (t_start). The views are valid until the next call (EventBatch
    copies what it keeps)."""

    def __init__(self) -> None:
        self.capacity, self.slots = 0, 0
        self._flat: dict[str, np.ndarray] = {}

    @staticmethod
    def layout(slots: int) -> dict[str, tuple[type, tuple[int, ...]]]:
        """Each array's dtype and per-particle shape, for `slots` rebound records."""
        return {'status': (np.int8, ()), 'event_t': (np.float64, ()),
                'event_state': (np.float64, (6,)), 'outcome': (np.int8, ()),
                'guard': (np.int8, ()), 't_start': (np.float64, ()),
                't_reached': (np.float64, ()), 'bounce_count': (np.int64, ()),
                'bounce_t': (np.float64, (slots,)),
                'bounce_data': (np.float64, (slots, BOUNCE_FIELDS))}

    def arrays(self, n: int, slots: int) -> dict[str, np.ndarray]:
        layout = self.layout(slots)
        if n > self.capacity or slots != self.slots:
            self.capacity, self.slots = max(n, 2 * self.capacity, 1024), slots
            self._flat = {k: np.empty(self.capacity * int(np.prod(shape, dtype=int)), dtype)
                          for k, (dtype, shape) in layout.items()}
        out = {}
        for k, (_, shape) in layout.items():
            flat = self._flat[k][:n * int(np.prod(shape, dtype=int))]
            out[k] = flat.reshape(shape + (n,)) if k == 'event_state' else \
                flat.reshape((n,) + shape)
        out['status'][:] = 0
        out['outcome'][:] = NO_OUTCOME
        out['guard'][:] = 0
        out['t_start'][:] = 0.0
        out['bounce_count'][:] = 0
        return out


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
        self.kernel_seconds = 0.0  # wall time of the last advance's tracer kernel
        self._configure()
        self.hot_spots = HotSpotMap.for_scenario(sc)
        self._work = AdvanceArrays()

    def _configure(self) -> None:
        sc = self.scenario
        p = sc.params
        self._kind = FLOW_KINDS[sc.kind]
        self.flow = make_flow(sc)
        self._prm = self.flow.params
        self._tab = tabulate(self.flow.profile, self._prm)
        self._c = force_constants(sc)
        self._g = stepper.geometry(
            sc.radius, sc.velocity_scale, sc.length, float(p['walls.contact'] == 'surface'),
            p['wall_radius_ratio'] * sc.radius, p['max_step'], p['step_fraction'],
            p['tolerance'])
        self._walls = walls.wall_settings(sc)
        self.particles.max_particles = p['max_particles']
        self.particles.forget_steps()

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
        with KERNEL_LOCK:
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
        with KERNEL_LOCK:
            stepper.acceleration_kernel(
                self._kind, self._prm, self._tab, self._g, self._c, state,
                np.broadcast_to(np.asarray(diameters, float), (k,)).copy(),
                np.broadcast_to(np.asarray(densities, float), (k,)).copy(), out)
        return out.T

    def advance(self, dt: float) -> EventBatch:
        """Advance every live particle by dt (s); remove those that hit a boundary and stay
        (or exit), and return their events with every rebound's, in time order.
        `accepted_steps` and `rejected_steps` grow by the steps this took; `kernel_seconds` is
        the wall time of its tracer kernel (the rest: the removal, the events, the maps)."""
        ps = self.particles
        n = ps.n
        self.kernel_seconds = 0.0
        w = self._work.arrays(n, BOUNCE_SLOTS)
        status, event_t, event_state, outcome, guard = (
            w['status'], w['event_t'], w['event_state'], w['outcome'], w['guard'])
        bounces: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # per pass: i, t, data
        if n:
            before = int(ps.steps[:n].sum()), int(ps.rejected[:n].sum())
            t_start, t_reached = w['t_start'], w['t_reached']
            bounce_count, bounce_t, bounce_data = (w['bounce_count'], w['bounce_t'],
                                                   w['bounce_data'])
            while True:  # a particle whose rebound record filled up goes on in another pass
                with KERNEL_LOCK, numba.parallel_chunksize(ADVANCE_CHUNK):
                    start = time.perf_counter()
                    stepper.advance_kernel(
                        self._kind, self._prm, self._tab, self._g, self._c, self._walls,
                        ps.state, ps.memo, ps.lead, ps.diameter, ps.density, ps.step, ps.error,
                        ps.steps, ps.rejected, ps.rebounds, n, float(dt), t_start, status,
                        event_t, event_state, outcome, guard, t_reached, bounce_count, bounce_t,
                        bounce_data)
                    self.kernel_seconds += time.perf_counter() - start
                if bounce_count.any():  # the mask alone takes 0.4-0.8 ms at 20 000
                    recorded = (np.arange(BOUNCE_SLOTS) < bounce_count[:, None]) & \
                        (t_start < dt)[:, None]  # (n, slots): this pass's rebounds
                    if recorded.any():
                        bounces.append((np.nonzero(recorded)[0], bounce_t[recorded],
                                        bounce_data[recorded]))
                paused = (status == stepper.ALIVE) & (t_start < dt) & (t_reached < dt)
                if not paused.any():
                    break
                t_start = np.where(paused, t_reached, dt)
            self.accepted_steps += int(ps.steps[:n].sum()) - before[0]
            self.rejected_steps += int(ps.rejected[:n].sum()) - before[1]
        done = status != stepper.ALIVE
        sc = self.scenario
        if not done.any() and not bounces:
            self.t += dt
            return EventBatch.empty(sc.radius, sc.length)
        batch = self._events(np.flatnonzero(done), status, event_t, event_state, outcome, guard,
                             bounces)
        ps.remove(done)
        self.t += dt
        self.hot_spots.add(batch)
        return batch

    def _events(self, idx, status, event_t, event_state, outcome, guard, bounces) -> EventBatch:
        """The EventBatch of the fates of particles `idx` and the rebounds (per kernel pass:
        particle indices, time offsets, bounce_data rows of stepper._record_bounce), in time
        order."""
        ps, sc = self.particles, self.scenario
        b_idx = np.concatenate([b[0] for b in bounces] or [np.zeros(0, np.int64)])
        b_t = np.concatenate([b[1] for b in bounces] or [np.zeros(0)])
        b_data = np.concatenate([b[2] for b in bounces] or [np.zeros((0, BOUNCE_FIELDS))])
        k, m = len(idx), len(b_idx)
        who = np.concatenate([idx, b_idx]).astype(np.int64)
        t = np.concatenate([event_t[idx], b_t])
        count = np.concatenate([ps.rebounds[idx], b_data[:, 10].astype(np.int64)])
        order = np.lexsort((count, t))  # by time; a particle's own events in their order
        who, t = who[order], t[order]

        def joined(fates, rebounds):
            return np.concatenate([fates, rebounds])[order]

        after = joined(np.zeros((k, 3)), b_data[:, 6:9])
        boundary = joined(status[idx], b_data[:, 9].astype(np.int8))
        return EventBatch(
            kind=joined(status[idx], np.full(m, REBOUND_EVENT, np.int8)),
            ids=ps.ids[who].copy(), t=self.t + t,
            state=joined(event_state[:, idx].T, b_data[:, :6]),
            diameter=ps.diameter[who].copy(), density=ps.density[who].copy(),
            label=[ps.labels[j] for j in ps.label[who]], radius=sc.radius, length=sc.length,
            steps=joined(ps.steps[idx], b_data[:, 11].astype(np.int64)),
            rejected=joined(ps.rejected[idx], b_data[:, 12].astype(np.int64)), boundary=boundary,
            outcome=joined(outcome[idx], np.full(m, walls.REBOUND, np.int8)),
            guard=joined(guard[idx], np.zeros(m, np.int8)),
            rebounds=count[order],
            velocity_after=after)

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
        copy.particles.remove(np.ones(1, bool))  # its compaction, for every array's type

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

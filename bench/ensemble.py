"""Ensemble benchmark (SPEC §7, issue 9 point 6, issue 16 point 7): time to an accurate answer
beside two sets of peers, the Cartesian particle ODE and our own meridional formulation.

    .venv-bench/bin/python bench/ensemble.py [--n 10000] [--cases a-drag,a-all,b-drag,b-all]
        [--runs 0.01s,fate] [--forms cartesian,meridional] [--peer-budget 300] [--json]
        (make bench; smoke test: --n 500 --quick)

N bidirectional-vortex particles (msg_configs/bv_thesis.yaml: SRM gas rho_f = 0.3 kg/m^3, wall at
r/a = 0.99, density ratio 100) start from the same states in every solver: r/a uniform in area
in [0.05, 0.9], theta uniform, z/a uniform in [0.01, 2], the gas velocity, and diameters
log-uniform in the band, (a) 10-50 um or (b) 1-50 um (one uniform draw per particle mapped to
either band), from a fixed seed. Forces: 'drag' is Schiller-Naumann drag alone, 'all' adds Faxen,
virtual mass, pressure gradient, Saffman and gravity (-9.81 m/s^2 along z). Each case runs to
t = 0.01 s ('0.01s') and to the fate ('fate': wall, headwall, exit; at most 0.5 s simulated).

Accuracy: a sample of particles stratified by diameter (the smallest and the largest included)
is integrated by `engine.reference.reference_trajectory(form='meridional')` (scipy Radau on the
cylindrical equations, independent right-hand side, terminal boundary events) at `--ref-rtol`,
and once more at ten times that rtol, whose largest difference is reported as the reference's
own uncertainty; the Cartesian Radau at ten times that rtol to 0.01 s is reported beside it (a
check of the meridional reference against the other form). A solver's error is the largest
|x - x_ref| / a over the sample at t = 0.01 s (or at the fate, if earlier) and at the fate event
(or at 0.5 s, if the particle is still alive), with the largest fate-time difference and the
fate-type mismatches beside it.

Solvers, on the same initial states:

- ours: `Simulation.advance` (the error-controlled exponential integrator in the meridional
  plane) at the default `tolerance` and at the others of `--tolerances`, all N particles, wall
  time of the `advance` calls (after `warm_up`), in calls of 0.01 s until no particle is left
  or the end time. Steps per particle from the simulation's accepted-step counter.
- diffrax (JAX on CPU, float64): the flow (regularised BV profiles, their s-derivatives and the
  Cartesian gradient and Laplacian, as `flows`) and the forces (`physics.forces`) written in
  jax.numpy, in two forms (`--forms`): 'cartesian', y = (x, v) / (a, U), and 'meridional',
  y = (r/a, theta, z/a, v_r/U, v_theta/U, v_z/U) with theta' = v_theta / r, r'' = a_r +
  v_theta^2 / r, v_theta' = a_theta - v_r v_theta / r, the forces sampled at (r, 0, z) (by
  axisymmetry the local-basis sample) and gravity turned by -theta; time t U/a. Both are checked
  before use against `sim.gas_sample`, `reference._derivative` and
  `reference._meridional_derivative`; drag-only cases compile a drag-only right-hand side.
  `jax.vmap` of `diffeqsolve` over particles in batches of `--jax-batch`, Tsit5 for (a),
  Kvaerno5 (its default root finder) for (b), `PIDController(rtol, atol=rtol)` (diffrax's
  default coefficients; theta's atol is rtol rad), dt0 chosen by diffrax, the boundaries as a
  terminal `diffrax.Event` located by Newton's method on the dense output. Compile time (per
  solver, form, force set and batch shape) is reported apart, not in the wall time. Once the
  batches have taken `--peer-budget` seconds the rest are not run and the time is scaled
  linearly to N: the particles are in random order, so this estimates the full run in such
  batches (a single vmap over all N would cost more: a vmapped solve runs until its slowest
  particle is done).
- solve_ivp: `scipy.integrate.solve_ivp` DOP853 and Radau, one particle at a time on the
  sample, through `reference_trajectory` in either form (compiled right-hand sides: about 20 us
  a call) and its boundary events, atol = rtol (a, U; theta rtol rad), mean wall time per
  particle scaled to N (the sample is spread evenly over log D, as the population is); steps
  are the accepted ones (len(sol.t) - 1), nfev beside them.

Each peer's rtol comes from a ladder on the sample: decades, the first just above our error (at
the default tolerance), looser while the error stays at or below ours and tighter until it
gets there, then half a decade looser if that still meets it; the loosest that matches is timed
on all N. Ratios are peer wall time over ours at the default tolerance. Targets (issue 16 point
7), at equal or better accuracy: >= 50x every Cartesian peer, and against diffrax in the
meridional form >= 10x Tsit5 on (a), >= 200x Kvaerno5 on (b) (meridional solve_ivp: reported,
no target); our steps per particle no more than Cartesian DOP853's.

`--json` prints one JSON object on the last line with every figure.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import sys
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import diffrax
import jax
import jax.numpy as jnp
import numba
import numpy as np
import optimistix as optx

from particle_sim.engine.events import EVENT_TYPES
from particle_sim.engine.reference import (
    _derivative,
    _meridional_derivative,
    _to_cartesian,
    _to_meridional,
    reference_trajectory,
)
from particle_sim.engine.simulation import Simulation
from particle_sim.flows.bidirectional_vortex import (
    _COSH_SQRT,
    _EXPM1_OVER_U,
    _SINH_SQRT,
    _SINH_SQRT_D,
)
from particle_sim.flows.series import SIN_OVER_U, SMALL_U
from particle_sim.physics import forces
from particle_sim.physics.forces import particle_coefficients
from particle_sim.physics.parameters import Scenario, defaults, scenario
from particle_sim.physics.params_file import read_params_file

jax.config.update('jax_enable_x64', True)

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / 'msg_configs' / 'bv_thesis.yaml'
BANDS = {'a': (10e-6, 50e-6), 'b': (1e-6, 50e-6)}
JAX_SOLVERS = {'a': 'Tsit5', 'b': 'Kvaerno5'}
OTHER_FORCES = ('faxen', 'virtual_mass', 'pressure_gradient', 'saffman', 'gravity')
CASES = ('a-drag', 'a-all', 'b-drag', 'b-all')
HORIZON = 0.01  # s, the short run
FATE_CAP = 0.5  # s simulated at most in the runs to the fate (default of --fate-cap)
CHUNK = 0.01  # s per advance call of our runs
DENSITY_RATIO = 100.0
MAX_STEPS = 1 << 22  # diffrax's cap on steps per particle
FORMS = ('cartesian', 'meridional')
TARGET_RATIO = 50.0  # over every Cartesian peer
MERIDIONAL_TARGETS = {'Tsit5': 10.0, 'Kvaerno5': 200.0}  # over diffrax in our formulation
LOOSEST, TIGHTEST = -1, -12  # decades of the peers' rtol ladder
RUNS = ('0.01s', 'fate')


# -- scenario and particles ------------------------------------------------------------------

def make_scenario(force_set: str, n: int, tolerance: float = defaults()['tolerance']
                  ) -> Scenario:
    """bv_thesis.yaml with Schiller-Naumann drag alone ('drag') or every force ('all'), room for
    n particles, and our step tolerance (nondimensional)."""
    over = read_params_file(SCENARIO)
    over['forces.drag'] = True
    over['forces.drag_law'] = 'schiller_naumann'
    for name in OTHER_FORCES:
        over[f'forces.{name}'] = force_set == 'all'
    over['gravity'] = [0.0, 0.0, -9.81]
    over['max_particles'] = max(n, 1)
    over['max_request_count'] = max(n, 1)
    over['tolerance'] = tolerance
    return scenario(over)


def full_forces(sc: Scenario) -> bool:
    """Whether any force but drag is on."""
    return any(sc[f'forces.{name}'] for name in OTHER_FORCES)


@dataclass
class Particles:
    """Initial states: `position` (n,3) m, `velocity` (n,3) m/s (the gas's), `diameter` (n,) m,
    `density` (n,) kg/m^3."""

    position: np.ndarray
    velocity: np.ndarray
    diameter: np.ndarray
    density: np.ndarray

    def take(self, idx) -> Particles:
        return Particles(self.position[idx], self.velocity[idx], self.diameter[idx],
                         self.density[idx])

    def __len__(self) -> int:
        return len(self.diameter)


def make_particles(sc: Scenario, n: int, band: str, seed: int) -> Particles:
    """n particles of the module docstring; the same seed gives the same states in either band
    (only the diameters' range differs)."""
    rng = np.random.default_rng(seed)
    a = sc.radius
    r = a * np.sqrt(rng.uniform(0.05**2, 0.9**2, n))
    theta = rng.uniform(0.0, 2.0 * math.pi, n)
    z = a * rng.uniform(0.01, 2.0, n)
    pos = np.column_stack([r * np.cos(theta), r * np.sin(theta), z])
    lo, hi = BANDS[band]
    dia = np.exp(math.log(lo) + rng.uniform(0.0, 1.0, n) * math.log(hi / lo))
    vel = Simulation(sc).gas_velocity(pos)
    return Particles(pos, vel, dia, np.full(n, sc.particle_density(DENSITY_RATIO)))


def stratified_sample(diameter: np.ndarray, k: int) -> np.ndarray:
    """Indices of k particles evenly spaced in diameter rank, the smallest and largest included."""
    order = np.argsort(diameter, kind='stable')
    return order[np.unique(np.round(np.linspace(0, len(order) - 1, k)).astype(int))]


# -- outcomes and errors ---------------------------------------------------------------------

@dataclass
class Ends:
    """Where runs ended: `t` (k,) s, `x` (k,3) m, `fate` (k,) 'alive' or an event type."""

    t: np.ndarray
    x: np.ndarray
    fate: np.ndarray

    def take(self, idx) -> Ends:
        return Ends(self.t[idx], self.x[idx], self.fate[idx])


def stack_ends(items: list[tuple[float, np.ndarray, str]]) -> Ends:
    """Ends from (t, x, fate) per particle."""
    return Ends(np.array([t for t, _, _ in items]), np.array([x for _, x, _ in items]),
                np.array([f for _, _, f in items]))


def compare(ends: Ends, ref: Ends, a: float) -> dict:
    """Largest position error / a, fate-time error (s) and fate mismatches against `ref`."""
    return {'max_error': float(np.max(np.linalg.norm(ends.x - ref.x, axis=1)) / a),
            'max_dt': float(np.max(np.abs(ends.t - ref.t))),
            'fate_mismatches': int(np.count_nonzero(ends.fate != ref.fate))}


# -- reference -------------------------------------------------------------------------------

def reference_ends(sc: Scenario, p: Particles, rtol: float, cap: float,
                   form: str = 'meridional') -> tuple[dict[str, Ends], float]:
    """Radau reference (in `form`) of every particle of p to HORIZON and to its fate (or cap,
    s); and its wall time (s)."""
    sim = Simulation(sc)
    short, fate = [], []
    t0 = time.perf_counter()
    for i in range(len(p)):
        ref = reference_trajectory(sim, p.position[i], p.velocity[i], p.diameter[i],
                                   p.density[i], cap, times=[HORIZON], rtol=rtol, form=form)
        fate.append((ref.t_fate, ref.state_fate[:3], ref.fate))
        if len(ref.t):  # alive at HORIZON
            short.append((HORIZON, ref.state[0, :3], 'alive'))
        else:
            short.append(fate[-1])
    return {'0.01s': stack_ends(short), 'fate': stack_ends(fate)}, time.perf_counter() - t0


# -- ours ------------------------------------------------------------------------------------

def run_ours(sc: Scenario, p: Particles, t_end: float) -> dict:
    """Our engine on every particle to t_end (s) or its fate, in advance calls of CHUNK: wall
    time of the calls (s), Ends, steps per particle."""
    sim = Simulation(sc)
    sim.warm_up()
    sim.add_particles(p.position, p.velocity, p.diameter, p.density)
    n = len(p)
    t_out, x_out = np.zeros(n), np.zeros((n, 3))
    fate = np.full(n, 'alive', dtype=object)
    wall = 0.0
    while sim.particles.n and sim.t < t_end * (1.0 - 1e-12):
        t0 = time.perf_counter()
        batch = sim.advance(min(CHUNK, t_end - sim.t))
        wall += time.perf_counter() - t0
        ids = batch.ids.astype(np.int64)
        t_out[ids], x_out[ids] = batch.t, batch.state[:, :3]
        fate[ids] = [EVENT_TYPES[int(k)] for k in batch.kind]
    live = sim.particles.ids[:sim.particles.n].astype(np.int64)
    x_out[live] = sim.particles.state[:3, :sim.particles.n].T
    t_out[live] = sim.t
    return {'wall_s': wall, 'ends': Ends(t_out, x_out, fate.astype(str)),
            'steps_per_particle': sim.accepted_steps / n,
            'rejected_per_particle': sim.rejected_steps / n, 'alive_at_end': int(sim.particles.n)}


# -- diffrax (JAX) ---------------------------------------------------------------------------

def _horner_d2(coef, x):
    """Value and first two derivatives of sum_k coef[k] x^k (coef: a numpy array)."""
    p = dp = d2p = jnp.zeros_like(x)
    for ck in coef[::-1]:
        d2p = d2p * x + 2.0 * dp
        dp = dp * x + p
        p = p * x + ck
    return p, dp, d2p


def _over_u_d2(u, g, dg, d2g, taylor):
    """g(u)/u and its two u-derivatives for g(0) = 0: the Taylor series of the ratio below
    SMALL_U, the closed form above (as `flows.series.over_u_d2`)."""
    small = u < SMALL_U
    us = jnp.where(small, 1.0, u)
    f = g / us
    df = (dg - f) / us
    d2f = (d2g - 2.0 * df) / us
    t0, t1, t2 = _horner_d2(taylor, jnp.where(small, u, 0.0))
    return jnp.where(small, t0, f), jnp.where(small, t1, df), jnp.where(small, t2, d2f)


def _wall_factor_d2(s, vortex_reynolds: float):
    """h = cosh(sqrt(V s)) / cosh(sqrt(V)) and dh/ds, d2h/ds2, overflow-free (as the flows)."""
    c = math.sqrt(vortex_reynolds)
    denom = 1.0 + math.exp(-2.0 * c)
    v2 = 0.5 * vortex_reynolds
    x = vortex_reynolds * s
    small = x < 1.0
    inv_cosh = 2.0 * math.exp(-c) / denom
    xs = jnp.where(small, x, 0.0)
    y = jnp.sqrt(jnp.where(small, 1.0, x))
    ep, em = jnp.exp(y - c), jnp.exp(-y - c)
    ch, sh = (ep + em) / denom, (ep - em) / denom
    h = jnp.where(small, inv_cosh * _horner_d2(_COSH_SQRT, xs)[0], ch)
    dh = jnp.where(small, v2 * inv_cosh * _horner_d2(_SINH_SQRT, xs)[0], v2 * sh / y)
    d2h = jnp.where(small, v2 * v2 * inv_cosh * _horner_d2(_SINH_SQRT_D, xs)[0],
                    v2 * v2 * (y * ch - sh) / (y * y * y))
    return h, dh, d2h


def bv_profile_jax(s, kappa: float, vortex_reynolds: float):
    """(P, P', P'', Q, Q', Q'', Z, Z', Z'') at s = r^2: thesis eqs 3.26-3.28, regularised."""
    h, dh, d2h = _wall_factor_d2(s, vortex_reynolds)
    w = 1.0 - h
    u = math.pi * s
    su, cu = jnp.sin(u), jnp.cos(u)
    sn, dsn, d2sn = _over_u_d2(u, su, cu, -su, SIN_OVER_U)
    sn, dsn, d2sn = math.pi * sn, math.pi**2 * dsn, math.pi**3 * d2sn
    a4 = 0.25 * vortex_reynolds
    v = a4 * s
    e = jnp.exp(-v)
    q, dq, d2q = _over_u_d2(v, -jnp.expm1(-v), e, -e, _EXPM1_OVER_U)
    q, dq, d2q = a4 * q, a4**2 * dq, a4**3 * d2q
    dcz, d2cz = -math.pi * su, -math.pi**2 * cu
    k2 = 2.0 * math.pi * kappa
    return (-kappa * sn * w, -kappa * (dsn * w - sn * dh),
            -kappa * (d2sn * w - 2.0 * dsn * dh - sn * d2h),
            q * w, dq * w - q * dh, d2q * w - 2.0 * dq * dh - q * d2h,
            k2 * cu * w, k2 * (dcz * w - cu * dh), k2 * (d2cz * w - 2.0 * dcz * dh - cu * d2h))


def bv_sample_jax(point, kappa: float, vortex_reynolds: float):
    """Velocity (3,), gradient (3,3) G[i,j] = du_i/dx_j and Laplacian (3,) at a nondimensional
    point (3,) (as `flows.axisymmetric.cartesian_sample`)."""
    x, y, z = point[0], point[1], point[2]
    s = x * x + y * y
    p, dp, d2p, q, dq, d2q, zz, dz, d2z = bv_profile_jax(s, kappa, vortex_reynolds)
    lap_p = 8.0 * dp + 4.0 * s * d2p
    lap_q = 8.0 * dq + 4.0 * s * d2q
    zero = jnp.zeros_like(x)
    vel = jnp.stack([p * x - q * y, p * y + q * x, zz * z])
    grad = jnp.stack([
        jnp.stack([p + 2.0 * x * x * dp - 2.0 * x * y * dq,
                   2.0 * x * y * dp - q - 2.0 * y * y * dq, zero]),
        jnp.stack([2.0 * x * y * dp + q + 2.0 * x * x * dq,
                   p + 2.0 * y * y * dp + 2.0 * x * y * dq, zero]),
        jnp.stack([2.0 * x * z * dz, 2.0 * y * z * dz, zz])])
    lap = jnp.stack([x * lap_p - y * lap_q, y * lap_p + x * lap_q,
                     z * (4.0 * dz + 4.0 * s * d2z)])
    return vel, grad, lap


def _safe_sqrt(x):
    """sqrt(x) with a zero (not NaN) derivative at x = 0, for the implicit solver's Jacobian."""
    pos = x > 0.0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


class JaxModel:
    """The particle ODE of a BV scenario in jax.numpy, nondimensional (lengths by a, speeds by
    U, time t U/a), in either form: 'cartesian', y = (x, y, z, v_x, v_y, v_z), or
    'meridional', y = (r, theta, z, v_r, v_theta, v_z) with theta' = v_theta / r and the
    centrifugal and Coriolis terms (thesis Table 2-2, as `reference._meridional_derivative`).
    Per-particle arguments: `coef` (6,), `particle_coefficients` (SI), and the wall radius / a;
    `c` the scenario's force constants. `full` (static) selects every force; without it the
    model is drag alone and XLA drops the unused gradient and Laplacian."""

    def __init__(self, sc: Scenario):
        p = sc.params
        self.kappa, self.vortex_reynolds = p['bv.kappa'], p['bv.vortex_reynolds']
        self.a, self.u = sc.radius, sc.velocity_scale
        self.length = sc.length_ratio
        self._compiled: dict[tuple[str, str, bool, int], object] = {}
        self.compile_s: dict[str, float] = {}

    def acceleration(self, point, vel_p, gravity, coef, c, full: bool):
        """dv/dt (3,) m/s^2 at a nondimensional point (3,) and particle velocity vel_p (3,)
        / U, in the Cartesian basis of the point; `gravity` (3,) m/s^2 in that basis: drag
        (Schiller-Naumann if c says so) and, if full, Faxen, virtual mass, pressure gradient,
        Saffman and gravity (as `physics.forces`). At (r, 0, z) the Cartesian basis is the
        local cylindrical one, so this is also the meridional form's acceleration."""
        a, u = self.a, self.u
        vel, grad, lap = bv_sample_jax(point, self.kappa, self.vortex_reynolds)
        vel, grad, lap = vel * u, grad * (u / a), lap * (u / (a * a))
        slip = vel - vel_p * u
        re = coef[1] * _safe_sqrt(jnp.dot(slip, slip))
        f = 1.0 + c[forces.SCHILLER] * 0.15 * jnp.where(re > 0.0, jnp.where(re > 0.0, re, 1.0)
                                                        ** 0.687, 0.0)
        if not full:
            return coef[0] * f * slip
        omega = jnp.stack([grad[2, 1] - grad[1, 2], grad[0, 2] - grad[2, 0],
                           grad[1, 0] - grad[0, 1]])
        root = _safe_sqrt(_safe_sqrt(jnp.dot(omega, omega)))
        lift = jnp.where(root > 0.0, coef[5] / jnp.where(root > 0.0, root, 1.0), 0.0)
        return (coef[0] * f * slip + coef[2] * lap + coef[3] * (grad @ vel)
                + coef[4] * gravity + lift * jnp.cross(slip, omega))

    def rhs_cartesian(self, _t, y, args, full: bool):
        """y' of the Cartesian form, nondimensional."""
        coef, _r_wall, c = args
        acc = self.acceleration(y[:3], y[3:], c[forces.GX:forces.GZ + 1], coef, c, full)
        return jnp.concatenate([y[3:], acc * (self.a / self.u**2)])

    def rhs_meridional(self, _t, y, args, full: bool):
        """y' of the meridional form, nondimensional: the forces sampled at (r, 0, z) (the
        local basis, by axisymmetry), gravity turned by -theta, the frame terms added."""
        coef, _r_wall, c = args
        r, theta, z, vr, vt, vz = (y[k] for k in range(6))
        ct, st = jnp.cos(theta), jnp.sin(theta)
        gx, gy, gz = c[forces.GX], c[forces.GY], c[forces.GZ]
        gravity = jnp.stack([gx * ct + gy * st, gy * ct - gx * st, gz])
        acc = self.acceleration(jnp.stack([r, jnp.zeros_like(r), z]), y[3:], gravity, coef, c,
                                full) * (self.a / self.u**2)
        return jnp.stack([vr, vt / r, vz, acc[0] + vt * vt / r, acc[1] - vr * vt / r, acc[2]])

    def _solve_one(self, solver_name: str, form: str, full: bool, y0, coef, r_wall, c, rtol,
                   t1):
        length = self.length
        meridional = form == 'meridional'

        # diffrax calls these with keywords t, y, args and more
        def wall(t, y, args, **kwargs):
            if meridional:
                return y[0] / args[1] - 1.0
            return (y[0] * y[0] + y[1] * y[1]) / (args[1] * args[1]) - 1.0

        def headwall(t, y, args, **kwargs):
            return -y[2]

        def exit_plane(t, y, args, **kwargs):
            return y[2] - length

        event = diffrax.Event((wall, headwall, exit_plane),
                              root_finder=optx.Newton(rtol=1e-12, atol=1e-12), direction=True)
        rhs = self.rhs_meridional if meridional else self.rhs_cartesian
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(partial(rhs, full=full)), getattr(diffrax, solver_name)(),
            0.0, t1, None, y0,
            args=(coef, r_wall, c), stepsize_controller=diffrax.PIDController(rtol=rtol,
                                                                              atol=rtol),
            event=event, max_steps=MAX_STEPS, throw=False)
        good = (sol.result == diffrax.RESULTS.successful) | \
            (sol.result == diffrax.RESULTS.event_occurred)
        return (sol.ts[-1], sol.ys[-1], jnp.stack(sol.event_mask), good,
                sol.stats['num_accepted_steps'], sol.stats['num_rejected_steps'])

    def _solver(self, solver_name: str, form: str, full: bool, args: tuple):
        """The jitted vmapped solve for this solver, form, force set and batch shape, compiled
        on first use."""
        key = (solver_name, form, full, args[0].shape[0])
        if key not in self._compiled:
            fn = jax.jit(jax.vmap(partial(self._solve_one, solver_name, form, full),
                                  in_axes=(0, 0, 0, None, None, None)))
            t0 = time.perf_counter()
            self._compiled[key] = fn.lower(*args).compile()
            name = f'{solver_name} {form} {"all" if full else "drag"} batch {key[3]}'
            self.compile_s[name] = time.perf_counter() - t0
        return self._compiled[key]

    def inputs(self, sc: Scenario, p: Particles, form: str = 'cartesian') -> tuple:
        """Nondimensional initial states in `form`, per-particle coefficients and wall radii."""
        c = forces.force_constants(sc)
        y0 = np.hstack([p.position / self.a, p.velocity / self.u])
        if form == 'meridional':
            y0 = np.array([_to_meridional(y) for y in y0])
        coef = np.array([particle_coefficients(d, rho, c) for d, rho in zip(p.diameter,
                                                                              p.density,
                                                                              strict=True)])
        r_wall = (sc['wall_radius_ratio'] * sc.radius
                  - float(sc['wall_contact'] == 'surface') * 0.5 * p.diameter) / self.a
        return y0, coef, r_wall, c

    def solve(self, solver_name: str, form: str, sc: Scenario, p: Particles, rtol: float,
              t_end: float, batch: int, budget: float) -> dict:
        """vmapped diffeqsolve in `form` in batches of `batch` particles (the last one padded)
        until all are done or `budget` s is spent; wall time excludes compilation."""
        y0, coef, r_wall, c = self.inputs(sc, p, form)
        n = len(p)
        batch = min(batch, n)
        t1 = t_end * self.u / self.a
        outs, wall, done = [], 0.0, 0
        while done < n and (done == 0 or wall < budget):
            idx = np.arange(done, done + batch) % n  # the last batch wraps round (padding)
            args = (jnp.asarray(y0[idx]), jnp.asarray(coef[idx]), jnp.asarray(r_wall[idx]),
                    jnp.asarray(c), jnp.asarray(rtol), jnp.asarray(t1))
            fn = self._solver(solver_name, form, full_forces(sc), args)
            t0 = time.perf_counter()
            out = jax.block_until_ready(fn(*args))
            wall += time.perf_counter() - t0
            keep = min(batch, n - done)
            outs.append([np.asarray(o)[:keep] for o in out])
            done += keep
        t, ys, mask, good, acc, rej = (np.concatenate(col) for col in zip(*outs, strict=True))
        names = np.array(['wall_impact', 'headwall', 'exit'])
        fate = np.where(mask.any(axis=1), names[np.argmax(mask, axis=1)], 'alive')
        if form == 'meridional':
            ys = _to_cartesian(ys)
        return {'wall_s': wall * n / done, 'measured_particles': done, 'measured_wall_s': wall,
                'ends': Ends(t * self.a / self.u, ys[:, :3] * self.a, fate),
                'steps_per_particle': float(acc.mean()),
                'rejected_per_particle': float(rej.mean()),
                'failed': int(np.count_nonzero(~good))}

    def check(self, sc: Scenario, p: Particles) -> dict:
        """Largest differences from the package, for p: the gas sample (relative to the
        largest magnitude of each quantity), dv/dt of the Cartesian form at slipping states
        against `reference._derivative`, and the meridional form's whole y' against
        `reference._meridional_derivative` at the same states (relative; theta' weighted by
        r, the position it moves), with the scenario's gravity and with gravity tilted off the
        axis."""
        sim = Simulation(sc)
        pts = p.position / self.a
        sample = jax.jit(jax.vmap(partial(bv_sample_jax, kappa=self.kappa,
                                          vortex_reynolds=self.vortex_reynolds)))
        mine = [np.asarray(m) for m in sample(jnp.asarray(pts))]
        ref = sim.gas_sample(p.position)
        scales = (self.u, self.u / self.a, self.u / self.a**2)
        gas = max(float(np.max(np.abs(m * s - r)) / np.max(np.abs(r)))
                  for m, s, r in zip(mine, scales, ref, strict=True))
        y0, coef, _r, c = self.inputs(sc, p)
        rng = np.random.default_rng(1)
        y0[:, 3:] += rng.normal(0.0, 0.2, (len(p), 3))
        full = full_forces(sc)
        cart = jax.jit(jax.vmap(partial(self.rhs_cartesian, full=full),
                                in_axes=(None, 0, (0, None, None))))
        mer = jax.jit(jax.vmap(partial(self.rhs_meridional, full=full),
                               in_axes=(None, 0, (0, None, None))))
        ym = np.array([_to_meridional(y) for y in y0])
        si = np.array([self.u] * 3 + [self.u**2 / self.a] * 3)
        worst_cart = worst_mer = 0.0
        tilted = c.copy()  # gravity off the axis too, which the meridional form turns by theta
        tilted[forces.GX:forces.GZ + 1] = (5.0, -7.0, -9.81)
        for cc in (c, tilted):
            mine_cart = np.asarray(cart(0.0, jnp.asarray(y0), (jnp.asarray(coef), 0.0,
                                                               jnp.asarray(cc))))
            mine_mer = np.asarray(mer(0.0, jnp.asarray(ym), (jnp.asarray(coef), 0.0,
                                                             jnp.asarray(cc))))
            for i in range(len(p)):
                y_si = np.concatenate([y0[i, :3] * self.a, y0[i, 3:] * self.u])
                ref_cart = _derivative(sim._kind, sim._prm, sim._g, coef[i], cc, y_si)[3:]
                worst_cart = max(worst_cart, float(np.linalg.norm(mine_cart[i, 3:] * si[3:]
                                                                  - ref_cart)
                                                   / np.linalg.norm(ref_cart)))
                ym_si = ym[i] * np.array([self.a, 1.0, self.a, self.u, self.u, self.u])
                ref_mer = _meridional_derivative(sim._kind, sim._prm, sim._g, coef[i], cc,
                                                 ym_si)
                got = mine_mer[i] * si * np.array([1.0, 1.0 / self.a, 1.0, 1.0, 1.0, 1.0])
                weight = np.array([1.0, ym_si[0], 1.0, 1.0, 1.0, 1.0])
                for block in (slice(0, 3), slice(3, 6)):
                    worst_mer = max(worst_mer, float(
                        np.linalg.norm((got - ref_mer)[block] * weight[block])
                        / np.linalg.norm(ref_mer[block] * weight[block])))
        return {'gas_max_rel': gas, 'acceleration_max_rel': worst_cart,
                'meridional_rhs_max_rel': worst_mer}


# -- solve_ivp ---------------------------------------------------------------------------------

def ivp_solve(sim: Simulation, p: Particles, method: str, form: str, rtol: float,
              t_end: float) -> dict:
    """solve_ivp per particle of p to t_end or its fate, in `form`: mean wall time (s), Ends,
    steps."""
    items, walls, steps, nfev = [], [], [], []
    for i in range(len(p)):
        t0 = time.perf_counter()
        try:
            sol = reference_trajectory(sim, p.position[i], p.velocity[i], p.diameter[i],
                                       p.density[i], t_end, rtol=rtol, method=method,
                                       form=form)
        except RuntimeError:
            walls.append(time.perf_counter() - t0)
            items.append((t_end, np.full(3, np.nan), 'failed'))
            continue
        walls.append(time.perf_counter() - t0)
        items.append((sol.t_fate, sol.state_fate[:3], sol.fate))
        steps.append(sol.steps)
        nfev.append(sol.nfev)
    return {'mean_wall_s': float(np.mean(walls)), 'ends': stack_ends(items),
            'steps_per_particle': float(np.mean(steps)), 'nfev_per_particle':
            float(np.mean(nfev))}


# -- rtol ladder -------------------------------------------------------------------------------

def ladder(run, target: float) -> tuple[float, dict, list]:
    """The loosest rtol 10^e, whole e in [TIGHTEST, LOOSEST], whose run has 'max_error' <=
    target (else the tightest), then half a decade looser if that still meets it. The first
    try is the decade just above the target; returns the rtol, its run and every (rtol,
    error) tried. run(rtol) -> dict."""
    tried = {}

    def meets(e):
        if e not in tried:
            tried[e] = run(10.0**e)
        return tried[e]['max_error'] <= target

    e = min(LOOSEST, math.floor(math.log10(target)) + 1)
    ok = meets(e)
    while ok and e < LOOSEST and meets(e + 1):
        e += 1
    while not ok and e > TIGHTEST:
        e -= 1
        ok = meets(e)
    if ok and e < LOOSEST and meets(e + 0.5):
        e += 0.5
    return 10.0**e, tried[e], [(10.0**k, tried[k]['max_error']) for k in sorted(tried)]


def choose_rtol(run, target: float, fixed: float | None) -> tuple[float, dict, list]:
    """The ladder's rtol, or the run at `fixed` alone when given."""
    if fixed is None:
        return ladder(run, target)
    res = run(fixed)
    return fixed, res, [(fixed, res['max_error'])]


# -- the benchmark ---------------------------------------------------------------------------

def peer_row(name: str, form: str, rtol: float, run: dict, history: list, ours_wall: float,
             note: str) -> dict:
    """A table row of a peer: its figures, the ladder it came from, its ratio to ours and the
    ratio it must reach (None: no target)."""
    row = {k: v for k, v in run.items() if k != 'ends'}
    row.update(name=name, form=form, rtol=rtol, ladder=history, note=note,
               ratio=row['wall_s'] / ours_wall if ours_wall > 0 else math.inf,
               target=peer_target(name, form))
    return row


def peer_target(name: str, form: str) -> float | None:
    """The ratio a peer must reach (issue 16 point 7): TARGET_RATIO for every Cartesian one,
    MERIDIONAL_TARGETS for diffrax in the meridional form, none for meridional solve_ivp."""
    if form == 'cartesian':
        return TARGET_RATIO
    solver = name.split()[1]
    return MERIDIONAL_TARGETS.get(solver) if name.startswith('diffrax') else None


def scored(solve, ref: Ends, a: float):
    """solve(rtol) -> dict with 'ends', as a function that adds the errors against ref."""
    def run(rtol: float) -> dict:
        res = solve(rtol)
        res.update(compare(res['ends'], ref, a))
        return res
    return run


def run_case(case: str, args, model: JaxModel) -> dict:
    """Every solver on one case (band-forces), each run of args.runs, each peer form of
    args.forms; the figures of the JSON."""
    band, force_set = case.split('-')
    n = args.n
    sc = make_scenario(force_set, n, args.tolerance)
    a = sc.radius
    p = make_particles(sc, n, band, args.seed)
    idx = stratified_sample(p.diameter, args.sample)
    sample = p.take(idx)
    cap = args.fate_cap if 'fate' in args.runs else HORIZON
    refs, ref_wall = reference_ends(sc, sample, args.ref_rtol, cap)
    loose, _ = reference_ends(sc, sample, 10.0 * args.ref_rtol, cap)
    cart, cart_wall = reference_ends(sc, sample, 10.0 * args.ref_rtol, HORIZON, 'cartesian')
    out = {'band_um': [d * 1e6 for d in BANDS[band]], 'forces': force_set,
           'sample_diameters_um': [float(d * 1e6) for d in sample.diameter],
           'reference': {'rtol': args.ref_rtol, 'form': 'meridional', 'wall_s': ref_wall,
                         'uncertainty': {r: compare(loose[r], refs[r], a) for r in args.runs},
                         'cartesian_check': {'rtol': 10.0 * args.ref_rtol, 'wall_s': cart_wall,
                                             **compare(cart['0.01s'], refs['0.01s'], a)},
                         'fates': {str(f): int(np.count_nonzero(refs['fate'].fate == f))
                                   for f in np.unique(refs['fate'].fate)}},
           'runs': {}}
    solver = JAX_SOLVERS[band]
    sim = Simulation(sc)
    for run in args.runs:
        t_end = args.fate_cap if run == 'fate' else HORIZON
        rows = []
        for tol in args.tolerances:
            ours = run_ours(make_scenario(force_set, n, tol), p, t_end)
            ours.update(compare(ours.pop('ends').take(idx), refs[run], a))
            ours.update(name='ours', form='meridional', rtol=tol, note='')
            rows.append(ours)
        mine = rows[args.tolerances.index(args.tolerance)]
        for row in rows:
            row['ratio'] = row['wall_s'] / mine['wall_s']
        target = mine['max_error']
        for form in args.forms:
            tag = '' if form == 'cartesian' else ' mer'
            if 'diffrax' in args.peers:
                rtol, best, history = choose_rtol(scored(partial(
                    model.solve, solver, form, sc, sample, t_end=t_end, batch=len(sample),
                    budget=math.inf), refs[run], a), target, args.peer_rtol)
                full = model.solve(solver, form, sc, p, rtol, t_end, args.jax_batch,
                                   args.peer_budget)
                full.update({k: best[k] for k in ('max_error', 'max_dt', 'fate_mismatches')})
                note = '' if full['measured_particles'] == n else \
                    f'{full["measured_particles"]} of {n} particles timed (budget), scaled'
                if full['failed']:
                    note += f' ({full["failed"]} failed)'
                rows.append(peer_row(f'diffrax {solver} vmap{tag}', form, rtol, full, history,
                                     mine['wall_s'], note))
            for method in ('DOP853', 'Radau'):
                if method.lower() in args.peers:
                    rtol, best, history = choose_rtol(scored(partial(
                        ivp_solve, sim, sample, method, form, t_end=t_end), refs[run], a),
                        target, args.peer_rtol)
                    best['wall_s'] = best['mean_wall_s'] * n
                    rows.append(peer_row(f'solve_ivp {method}{tag}', form, rtol, best, history,
                                         mine['wall_s'], f'{len(sample)} particles timed, '
                                         'scaled'))
        out['runs'][run] = rows
    return out


def print_case(case: str, res: dict, n: int) -> None:
    """The table of one case: a row per solver and run, wall times for n particles, the peers
    grouped by form ('mer': the meridional formulation, ours)."""
    ref = res['reference']
    lo, hi = res['band_um']
    check = ref['cartesian_check']
    print(f'\ncase {case}: {lo:g}-{hi:g} um, forces {res["forces"]}; reference meridional '
          f'Radau rtol {ref["rtol"]:g} on {len(res["sample_diameters_um"])} particles '
          f'({min(res["sample_diameters_um"]):.2f}-{max(res["sample_diameters_um"]):.2f} um; '
          f'fates {ref["fates"]}; {ref["wall_s"]:.0f} s); its uncertainty (against rtol '
          f'x10): ' + ', '.join(f'{r} {u["max_error"]:.1e} a' for r, u in
                               ref['uncertainty'].items())
          + f'; against Cartesian Radau rtol {check["rtol"]:g} at 0.01 s: '
          f'{check["max_error"]:.1e} a ({check["fate_mismatches"]} fate mismatches, '
          f'{check["wall_s"]:.0f} s)')
    for run, rows in res['runs'].items():
        print(f'  run {run}: {"solver":<26} {"rtol/tol":>8} {f"wall s ({n})":>14} '
              f'{"err/a":>8} {"|dt| s":>8} {"fate x":>6} {"steps":>8} {"x ours":>8} '
              f'{"target":>6}')
        for row in rows:
            target = row.get('target')
            print(f'  {"":<8} {row["name"]:<26} {row["rtol"]:8.1e} {row["wall_s"]:14.2f} '
                  f'{row["max_error"]:8.1e} {row["max_dt"]:8.1e} {row["fate_mismatches"]:6d} '
                  f'{row["steps_per_particle"]:8.0f} {row["ratio"]:8.1f} '
                  f'{"" if target is None else f"{target:g}x":>6}  {row["note"]}', flush=True)


def verdict(results: dict, tolerance: float) -> dict:
    """Issue 16 point 7's targets per case, run and peer set (form): every peer of the set
    with a target at or above it in ratio, at equal or better accuracy; and our steps per
    particle no more than Cartesian DOP853's. A peer that did not reach our error gives a
    lower bound on its time: enough to meet a target, not to miss it ('inconclusive')."""
    out = {}
    for case, res in results.items():
        for run, rows in res['runs'].items():
            mine = next(r for r in rows if r['name'].startswith('ours') and r['rtol'] == tolerance)
            for form in FORMS:
                peers = [r for r in rows if not r['name'].startswith('ours')
                         and r['form'] == form]
                if not peers:
                    continue
                held = [r for r in peers if r['target'] is not None]
                slow = [r for r in held if r['ratio'] < r['target']]
                unmatched = [r['name'] for r in peers if r['max_error'] > mine['max_error']]
                status = 'no target' if not held else 'met' if not slow else \
                    'inconclusive' if all(r['max_error'] > mine['max_error'] for r in slow) \
                    else 'MISSED'
                dop = [r for r in peers if r['name'] == 'solve_ivp DOP853']
                out[f'{case} {run} {form}'] = {
                    'time': status, 'unmatched_peers': unmatched,
                    'ratios': {r['name']: r['ratio'] for r in peers},
                    'min_ratio': min((r['ratio'] for r in peers), default=None),
                    'steps': None if not dop else
                    mine['steps_per_particle'] <= dop[0]['steps_per_particle']}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--n', type=int, default=10_000, help='particles (default 10000)')
    ap.add_argument('--cases', default=None,
                    help=f'comma list of {", ".join(CASES)} (default all; --quick: a-drag,b-all)')
    ap.add_argument('--tolerance', type=float, default=defaults()['tolerance'],
                    help='our tolerance whose error the peers must match (default: the '
                    'parameter\'s default, %(default)g)')
    ap.add_argument('--tolerances', default='1e-6,1e-7,1e-9',
                    help='our other tolerances run (default 1e-6,1e-7,1e-9)')
    ap.add_argument('--peers', default='diffrax,dop853,radau',
                    help='comma list of diffrax, dop853, radau (default all)')
    ap.add_argument('--forms', default=','.join(FORMS),
                    help='peer sets: comma list of cartesian, meridional (default both)')
    ap.add_argument('--runs', default=','.join(RUNS),
                    help=f'comma list of {", ".join(RUNS)} (default both)')
    ap.add_argument('--skip-peers', action='store_true', help='ours and the reference only')
    ap.add_argument('--sample', type=int, default=12,
                    help='reference sample, also the solve_ivp particles (default 12)')
    ap.add_argument('--ref-rtol', type=float, default=1e-11, help='reference rtol (1e-11)')
    ap.add_argument('--fate-cap', type=float, default=FATE_CAP,
                    help=f'simulated time limit of the runs to the fate, s ({FATE_CAP})')
    ap.add_argument('--peer-budget', type=float, default=300.0,
                    help='wall time per diffrax run before scaling from a subset, s (300)')
    ap.add_argument('--jax-batch', type=int, default=200,
                    help='particles per vmapped diffrax call (default 200)')
    ap.add_argument('--peer-rtol', type=float, default=None,
                    help='run every peer at this rtol instead of the ladder')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--quick', action='store_true',
                    help='smoke test: cases a-drag,b-all, sample 3, reference rtol 1e-8, our '
                    'default tolerance only, fate cap 0.02 s, peers at rtol 1e-3, peer budget '
                    '5 s, diffrax batches of the sample')
    ap.add_argument('--json', action='store_true', help='one JSON object on the last line')
    args = ap.parse_args(argv)
    args.cases = [c for c in (args.cases or ','.join(
        ('a-drag', 'b-all') if args.quick else CASES)).split(',') if c]
    args.peers = [] if args.skip_peers else [q for q in args.peers.lower().split(',') if q]
    args.tolerances = [float(t) for t in args.tolerances.split(',') if t]
    args.forms = [f for f in args.forms.lower().split(',') if f]
    args.runs = [r for r in args.runs.split(',') if r]
    for name, given, allowed in (('--cases', args.cases, CASES), ('--forms', args.forms, FORMS),
                                 ('--runs', args.runs, RUNS)):
        if not given or set(given) - set(allowed):
            ap.error(f'{name} takes a comma list of {", ".join(allowed)}, got {given}')
    if args.quick:
        args.sample, args.ref_rtol, args.tolerances = 3, 1e-8, [args.tolerance]
        args.fate_cap, args.peer_budget, args.jax_batch, args.peer_rtol = 0.02, 5.0, 3, 1e-3
    args.tolerances = sorted({*args.tolerances, args.tolerance}, reverse=True)
    load_before = os.getloadavg()
    started = time.perf_counter()

    model = JaxModel(make_scenario('all', 1))
    checks = {}
    for force_set in ('drag', 'all'):
        check_sc = make_scenario(force_set, 200)
        for name, value in model.check(check_sc, make_particles(check_sc, 200, 'b',
                                                                 args.seed + 1)).items():
            checks[name] = max(checks.get(name, 0.0), value)
    print(f'BV ensemble ({SCENARIO.relative_to(REPO)}, Schiller-Naumann drag), N={args.n}, '
          f'density ratio {DENSITY_RATIO:g}, runs {", ".join(args.runs)} (fate cap '
          f'{args.fate_cap:g} s), peers {", ".join(args.forms)}; numba threads '
          f'{numba.get_num_threads()}, JAX {jax.__version__} diffrax {diffrax.__version__} on '
          f'{jax.devices()[0].platform}, '
          f'{os.cpu_count()} cpus, load average {load_before[0]:.2f} before', flush=True)
    print(f'JAX model against the package: gas {checks["gas_max_rel"]:.1e}, Cartesian dv/dt '
          f'{checks["acceleration_max_rel"]:.1e}, meridional y\' '
          f'{checks["meridional_rhs_max_rel"]:.1e} (max relative)', flush=True)
    results = {}
    for case in args.cases:
        results[case] = run_case(case, args, model)
        print_case(case, results[case], args.n)
    load_after = os.getloadavg()
    print(f'\nload average {load_after[0]:.2f} after, {time.perf_counter() - started:.0f} s in '
          f'all; diffrax compile s (not in the wall times): '
          + ', '.join(f'{k} {v:.1f}' for k, v in model.compile_s.items()))
    targets = verdict(results, args.tolerance)
    print(f'targets (issue 16 point 7; our tolerance {args.tolerance:g}), at equal or better '
          f'error: every Cartesian peer >= {TARGET_RATIO:g}x our wall time; diffrax in the '
          'meridional form ' + ', '.join(f'{k} >= {v:g}x' for k, v in
                                         MERIDIONAL_TARGETS.items())
          + '; our steps <= Cartesian DOP853\'s')
    for key, v in targets.items():
        ratios = ', '.join(f'{k} {r:.1f}x' for k, r in v['ratios'].items())
        steps = '' if v['steps'] is None else \
            f'; steps <= DOP853: {"met" if v["steps"] else "MISSED"}'
        unmatched = (f'; not at our error: {", ".join(v["unmatched_peers"])}'
                     if v['unmatched_peers'] else '')
        print(f'  {key:<25} {v["time"]:<12} {ratios}{steps}{unmatched}')
    if args.json:
        print(json.dumps({
            'cases': results, 'targets': targets, 'model_check': checks,
            'compile_s': model.compile_s, 'n': args.n, 'tolerance': args.tolerance,
            'tolerances': args.tolerances, 'sample': args.sample, 'ref_rtol': args.ref_rtol,
            'fate_cap_s': args.fate_cap, 'horizon_s': HORIZON, 'peer_budget_s':
            args.peer_budget, 'jax_batch': args.jax_batch, 'seed': args.seed,
            'numba_threads': numba.get_num_threads(), 'cpus': os.cpu_count(),
            'jax': jax.__version__, 'diffrax': diffrax.__version__,
            'loadavg_before': load_before, 'loadavg_after': load_after,
            'wall_s_total': time.perf_counter() - started,
            'date': datetime.datetime.now().isoformat(timespec='seconds'),
            'machine': platform.processor() or platform.machine(),
        }, default=float))
    return 0


if __name__ == '__main__':
    sys.exit(main())

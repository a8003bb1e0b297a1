"""Tracer benchmark (SPEC §7): ns per particle-step on the BV reference case.

    .venv/bin/python bench/tracer.py --n 100000 --steps 20 --forces drag|all [--json]

One particle-step is one ETDRK4 step of one particle: `step_fraction = 0` and `max_step = dt`, so
each `Simulation.advance(dt)` call takes exactly one step per live particle. Each call is timed
and divided by the particles alive at its start; the median (and min) over the K calls is the
tracer's figure. Beside it, measured in the same run on the same particles:

- `numpy_rk4`: a plain-numpy vectorised classic RK4 of the same equations (4 stage evaluations per
  step, gas from the flow's numpy API `BidirectionalVortex.velocity` / `.sample`, forces in numpy;
  for `--forces all` the accelerations of `physics.forces.force_breakdown`). Explicit RK4 is not
  stable at this dt for the small particles, so every timed step starts from the same initial
  state: it times the cost of a step, not a usable trajectory.
- `solve_ivp`: `scipy.integrate.solve_ivp` per particle (stiff-capable LSODA, what a user would
  pick for 1 um particles) on a subset, over the same simulated span K dt, cost normalised as
  wall time / (subset particles x K), i.e. the cost of covering the tracer's simulated time per
  particle expressed per tracer step.

`--json` prints one JSON object on the last line.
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
from pathlib import Path

import numba
import numpy as np
from numba.core.caching import NullCache
from scipy.integrate import solve_ivp

from particle_sim.engine.simulation import Simulation
from particle_sim.flows import BidirectionalVortex, sample_points
from particle_sim.physics.forces import force_breakdown
from particle_sim.physics.parameters import Scenario, scenario
from particle_sim.physics.params_file import read_params_file

REPO = Path(__file__).resolve().parents[1]
REFERENCE = REPO / 'msg_configs' / 'bv_reference.yaml'
TARGETS_NS = {'drag': 100.0, 'all': 250.0}
# sample_points (the flows' numpy API) takes the profile function as an argument; numba's disk
# cache cannot key such a signature across processes (every run appends an entry and saving the
# index can raise "ReferenceError: underlying object has vanished"), so compile it in memory here.
sample_points._cache = NullCache()
OTHER_FORCES = ('faxen', 'virtual_mass', 'pressure_gradient', 'saffman', 'gravity')


def make_scenario(forces: str, dt: float, n: int, drag_law: str | None = None) -> Scenario:
    """The BV reference case with one step per advance(dt) call and room for n particles."""
    over = read_params_file(REFERENCE)
    over['forces.drag'] = True
    for name in OTHER_FORCES:
        over[f'forces.{name}'] = forces == 'all'
    if drag_law is not None:
        over['forces.drag_law'] = drag_law
    over['step_fraction'] = 0.0
    over['max_step'] = dt
    over['max_particles'] = max(n, 1)
    over['max_request_count'] = max(n, 1)
    return scenario(over)


def make_particles(sc: Scenario, n: int, seed: int):
    """Positions (n,3) m over the interior, diameters (n,) m, densities (n,) kg/m^3."""
    rng = np.random.default_rng(seed)
    a = sc.radius
    r = a * np.sqrt(rng.uniform(0.05**2, 0.95**2, n))  # uniform in area, r/a in [0.05, 0.95]
    theta = rng.uniform(0.0, 2.0 * math.pi, n)
    z = a * rng.uniform(0.5, 4.0, n)
    pos = np.column_stack([r * np.cos(theta), r * np.sin(theta), z])
    dia = np.exp(rng.uniform(math.log(1e-6), math.log(50e-6), n))
    rho = np.full(n, sc.particle_density(100.0))
    return pos, dia, rho


def time_tracer(sc: Scenario, pos, dia, rho, dt: float, steps: int, warmup: int = 2) -> dict:
    sim = Simulation(sc)
    sim.add_particles(pos, None, dia, rho)
    for _ in range(warmup):  # numba compile / cache load, first-touch of the arrays
        sim.advance(dt)
    per_step, alive = [], []
    for _ in range(steps):
        n = sim.particles.n
        t0 = time.perf_counter_ns()
        sim.advance(dt)
        elapsed = time.perf_counter_ns() - t0
        if n:
            per_step.append(elapsed / n)
            alive.append(n)
    return {'median': float(np.median(per_step)), 'min': float(np.min(per_step)),
            'alive_first': alive[0], 'alive_last': sim.particles.n,
            'particle_steps': int(sum(alive))}


class NumpyModel:
    """dv/dt of the scenario's forces in numpy, gas from the flow's numpy API (SI)."""

    def __init__(self, sc: Scenario, dia, rho, forces: str):
        p = sc.params
        self.sc = sc
        self.flow = BidirectionalVortex(p['bv.kappa'], p['bv.vortex_reynolds'])
        self.a, self.u = sc.radius, sc.velocity_scale
        self.mu, self.rho_f = sc.viscosity, sc.gas_density
        self.schiller = p['forces.drag_law'] == 'schiller_naumann'
        self.forces = forces
        self.dia, self.rho = dia, rho
        self.inv_tau = 18.0 * self.mu / (rho * dia * dia)  # drag only: C_m = 0
        self.re_per_speed = self.rho_f * dia / self.mu

    def gas_velocity(self, x):
        return self.flow.velocity(x / self.a) * self.u

    def acceleration(self, x, v):
        if self.forces == 'drag':
            w = self.gas_velocity(x) - v
            rate = self.inv_tau
            if self.schiller:
                re = self.re_per_speed * np.sqrt(np.einsum('ij,ij->i', w, w))
                rate = rate * (1.0 + 0.15 * re**0.687)
            return rate[:, None] * w
        a, u = self.a, self.u
        vel, grad, lap = self.flow.sample(x / a)
        return force_breakdown(self.sc, vel * u, grad * (u / a), lap * (u / a**2), v,
                               self.dia, self.rho)['acceleration']

    def rk4_step(self, x, v, h):
        k1x, k1v = v, self.acceleration(x, v)
        k2x = v + 0.5 * h * k1v
        k2v = self.acceleration(x + 0.5 * h * k1x, k2x)
        k3x = v + 0.5 * h * k2v
        k3v = self.acceleration(x + 0.5 * h * k2x, k3x)
        k4x = v + h * k3v
        k4v = self.acceleration(x + h * k3x, k4x)
        xn = x + (h / 6.0) * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
        vn = v + (h / 6.0) * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
        r2 = xn[:, 0] ** 2 + xn[:, 1] ** 2
        alive = (r2 < self.a**2) & (xn[:, 2] > 0.0) & (xn[:, 2] < self.sc.length)
        return xn, vn, alive


def check_numpy_model(model: NumpyModel, sim_sc: Scenario, pos, dia, rho, k: int = 200) -> float:
    """Largest relative difference of the numpy dv/dt from the engine's at slipping states."""
    sim = Simulation(sim_sc)
    rng = np.random.default_rng(1)
    x = pos[:k]
    v = sim.gas_velocity(x) + rng.normal(0.0, 1.0, (k, 3))
    sub = NumpyModel(model.sc, dia[:k], rho[:k], model.forces)
    mine = sub.acceleration(x, v)
    ref = sim.acceleration(x, v, dia[:k], rho[:k])
    return float(np.max(np.linalg.norm(mine - ref, axis=1) / np.linalg.norm(ref, axis=1)))


def time_numpy(sc: Scenario, pos, dia, rho, forces: str, dt: float, steps: int,
               gas_v) -> dict:
    model = NumpyModel(sc, dia, rho, forces)
    x0, v0 = pos.copy(), gas_v.copy()
    model.rk4_step(x0, v0, dt)  # warm-up
    per_step = []
    for _ in range(steps):
        t0 = time.perf_counter_ns()
        model.rk4_step(x0, v0, dt)
        per_step.append((time.perf_counter_ns() - t0) / len(dia))
    return {'median': float(np.median(per_step)), 'min': float(np.min(per_step)),
            'check': check_numpy_model(model, sc, pos, dia, rho)}


def time_solve_ivp(sc: Scenario, pos, dia, rho, forces: str, dt: float, steps: int,
                   gas_v, count: int, method: str) -> dict:
    span = steps * dt
    nfev, ok = [], 0
    walls = []
    for i in range(min(count, len(dia))):
        model = NumpyModel(sc, dia[i:i + 1], rho[i:i + 1], forces)

        def rhs(_t, y, model=model):
            x, v = y[None, :3], y[None, 3:]
            return np.concatenate([y[3:], model.acceleration(x, v)[0]])

        y0 = np.concatenate([pos[i], gas_v[i]])
        if i == 0:
            solve_ivp(rhs, (0.0, span), y0, method=method, rtol=1e-6, atol=1e-9)  # warm-up
        t0 = time.perf_counter_ns()
        sol = solve_ivp(rhs, (0.0, span), y0, method=method, rtol=1e-6, atol=1e-9)
        walls.append(time.perf_counter_ns() - t0)
        nfev.append(sol.nfev)
        ok += bool(sol.success)
    m = len(walls)
    return {'ns_per_particle_step': float(sum(walls) / (m * steps)), 'particles': m,
            'median_nfev': float(np.median(nfev)), 'succeeded': ok, 'method': method,
            'span_s': span}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--n', type=int, default=100_000, help='particles (default 100000)')
    ap.add_argument('--steps', type=int, default=20, help='timed steps K (default 20)')
    ap.add_argument('--forces', choices=('drag', 'all'), default='drag')
    ap.add_argument('--dt', type=float, default=1e-6, help='step, s (default 1e-6)')
    ap.add_argument('--ivp-particles', type=int, default=20,
                    help='particles integrated one by one with solve_ivp (default 20)')
    ap.add_argument('--ivp-method', default='LSODA', help='solve_ivp method (default LSODA)')
    ap.add_argument('--threads', type=int, default=0,
                    help='numba threads for the tracer (default 0: numba default)')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--json', action='store_true', help='one JSON object on the last line')
    args = ap.parse_args(argv)
    if args.threads > 0:
        numba.set_num_threads(args.threads)
    load_before = os.getloadavg()[0]

    sc = make_scenario(args.forces, args.dt, args.n)
    pos, dia, rho = make_particles(sc, args.n, args.seed)
    gas_v = Simulation(sc).gas_velocity(pos)
    drag_law = sc['forces.drag_law']

    tracer = time_tracer(sc, pos, dia, rho, args.dt, args.steps)
    stokes = None
    if args.forces == 'drag' and drag_law != 'stokes':
        stokes = time_tracer(make_scenario('drag', args.dt, args.n, 'stokes'), pos, dia, rho,
                             args.dt, args.steps)
    rk4 = time_numpy(sc, pos, dia, rho, args.forces, args.dt, args.steps, gas_v)
    ivp = time_solve_ivp(sc, pos, dia, rho, args.forces, args.dt, args.steps, gas_v,
                         args.ivp_particles, args.ivp_method)

    load_after = os.getloadavg()[0]
    t_ns = tracer['median']
    target = TARGETS_NS[args.forces]
    rows = [(f'tracer ETDRK4 ({drag_law})', t_ns, tracer['min'])]
    if stokes is not None:
        rows.append(('tracer ETDRK4 (stokes drag law)', stokes['median'], stokes['min']))
    rows.append((f'numpy RK4 ({drag_law})', rk4['median'], rk4['min']))
    rows.append((f'solve_ivp {ivp["method"]} per particle', ivp['ns_per_particle_step'], None))

    print(f'BV reference case ({REFERENCE.relative_to(REPO)}), forces={args.forces} '
          f'(drag_law {drag_law}), N={args.n}, K={args.steps} steps of dt={args.dt:g} s, '
          f'numba threads {numba.get_num_threads()} ({numba.threading_layer()}), '
          f'{os.cpu_count()} cpus, 1-min load average {load_before:.2f} before / '
          f'{load_after:.2f} after')
    print(f'particles alive: {tracer["alive_first"]} at the first timed step, '
          f'{tracer["alive_last"]} after the last')
    print(f'{"method":<36} {"ns/particle-step":>17} {"min":>10} {"x tracer":>9}')
    for name, med, mn in rows:
        mn_s = f'{mn:10.1f}' if mn is not None else f'{"-":>10}'
        print(f'{name:<36} {med:17.1f} {mn_s} {med / t_ns:9.2f}')
    verdict = 'met' if t_ns <= target else 'MISSED'
    print(f'target (SPEC §7): <= {target:g} ns per particle-step: {verdict} '
          f'(median {t_ns:.1f} ns)')
    print(f'numpy RK4: every timed step from the same initial state (cost only; explicit RK4 '
          f'is unstable at this dt); its dv/dt matches the engine to {rk4["check"]:.1e} '
          f'(max relative)')
    print(f'solve_ivp: {ivp["method"]} rtol 1e-6 atol 1e-9, {ivp["particles"]} particles one by '
          f'one over {ivp["span_s"]:g} s ({ivp["succeeded"]} succeeded, median '
          f'{ivp["median_nfev"]:.0f} RHS evaluations each); ns/particle-step = wall time / '
          f'({ivp["particles"]} particles x {args.steps} tracer steps)')
    if args.json:
        out = {
            'ns_per_particle_step': t_ns, 'min_ns_per_particle_step': tracer['min'],
            'numpy_rk4': rk4['median'], 'numpy_rk4_min': rk4['min'],
            'solve_ivp': ivp['ns_per_particle_step'], 'solve_ivp_method': ivp['method'],
            'solve_ivp_particles': ivp['particles'], 'solve_ivp_median_nfev': ivp['median_nfev'],
            'solve_ivp_normalisation': 'wall / (particles x steps)',
            'n': args.n, 'steps': args.steps, 'forces': args.forces, 'drag_law': drag_law,
            'dt': args.dt, 'threads': numba.get_num_threads(), 'cpus': os.cpu_count(),
            'threading_layer': numba.threading_layer(),
            'loadavg_before': load_before, 'loadavg_after': load_after,
            'target_ns': target, 'target_met': t_ns <= target,
            'alive_first': tracer['alive_first'], 'alive_last': tracer['alive_last'],
            'numpy_check_max_rel': rk4['check'],
            'date': datetime.datetime.now().isoformat(timespec='seconds'),
            'machine': platform.processor() or platform.machine(),
        }
        if stokes is not None:
            out['stokes_ns_per_particle_step'] = stokes['median']
        print(json.dumps(out))
    return 0


if __name__ == '__main__':
    sys.exit(main())

"""Tracer benchmark (SPEC §7): the tracer's cost per step beside a compiled RK4 baseline.

    .venv/bin/python bench/tracer.py [--forces drag|all|both] [--n 100000] [--calls 3]
        [--tick 1e-3] [--steps 100] [--repeats 5] [--threads T] [--set NAME=VALUE ...] [--json]

Case: the BV reference case (`msg_configs/bv_reference.yaml`) with the SRM gas (gas.density
0.3 kg/m^3), N particles uniform in area over r/a in [0.05, 0.95] and in z/a in [0.5, 4],
diameters log-uniform in 1-50 um, rho_p = 100 rho_f, starting at the gas velocity.

- Tracer, as it really runs: a `Simulation` at the file's `tolerance`, `max_step` and
  `step_fraction` (unless `--set`, applied to every mode), given the particles and advanced by
  `--calls` calls of `advance(tick)`. Its figure is the wall time of those calls over the steps
  they took, accepted + rejected (`Simulation.accepted_steps`, `.rejected_steps`; every
  particle, those that left included).
  Modes: drag alone (gravity off) with the Stokes and the Schiller–Naumann law (`--forces
  drag`), and every force of the file (`--forces all`); `both` runs the three.
- Baseline (`baseline_rk4`): a plain numba RK4 of the drag-only equations (Stokes) on the same
  particles through the engine's own flow function, `--steps` fixed steps of h per particle in
  one kernel call, h half RK4's stability limit for the smallest particle (so the whole 1-50 um
  band is stable; the cost of a step does not depend on h). Figure: wall / (N steps). Its
  Schiller–Naumann variant is reported for information; the targets are against the Stokes one.

Every figure is the median (and min) over `--repeats` repetitions, each on a fresh copy of the
particles, the baseline and tracer runs interleaved so that load drift hits both alike; numba
compilation and cache loading happen before any timing. The ratios tracer / Stokes baseline
(medians; "x base") are checked against SPEC §7: Stokes <= 1.5x, Schiller–Naumann <= 2x, all
forces <= 3x; "x law" is the ratio to the baseline of the tracer's own drag law.
`--json` prints one JSON object on the last line. A quick smoke run: `--n 20000 --repeats 2`.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numba
import numpy as np
from baseline_rk4 import drag_acceleration, drag_coefficients, rk4_drag, stable_step

from particle_sim.engine.simulation import Simulation
from particle_sim.physics.forces import force_breakdown
from particle_sim.physics.parameters import Scenario, scenario
from particle_sim.physics.params_file import parse_set, read_params_file

REPO = Path(__file__).resolve().parents[1]
REFERENCE = REPO / 'msg_configs' / 'bv_reference.yaml'
SRM_GAS_DENSITY = 0.3  # kg/m^3, Table 3-1's gas: the reading that reproduces the thesis
DIAMETER_BAND = (1e-6, 50e-6)  # m
OTHER_FORCES = ('faxen', 'virtual_mass', 'pressure_gradient', 'saffman', 'gravity')
# mode: (drag law or None for the file's, every force of the file on, target x baseline)
MODES = {'stokes': ('stokes', False, 1.5), 'schiller_naumann': ('schiller_naumann', False, 2.0),
         'all': (None, True, 3.0)}
LAWS = ('stokes', 'schiller_naumann')  # the baseline's drag laws
MODE_SETS = {'drag': ('stokes', 'schiller_naumann'), 'all': ('all',),
             'both': ('stokes', 'schiller_naumann', 'all')}


def make_scenario(mode: str, n: int, sets: dict | None = None) -> Scenario:
    """The BV reference case with the SRM gas, the forces of `mode`, room for n particles and
    the overrides `sets` ({name: value})."""
    drag_law, every_force, _ = MODES[mode]
    over = read_params_file(REFERENCE)
    over['gas.density'] = SRM_GAS_DENSITY
    over['forces.drag'] = True
    if not every_force:
        for name in OTHER_FORCES:
            over[f'forces.{name}'] = False
    if drag_law is not None:
        over['forces.drag_law'] = drag_law
    over['max_particles'] = max(n, over['max_particles'])
    over.update(sets or {})
    return scenario(over)


def make_particles(sc: Scenario, n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Positions (n,3) m over the interior, diameters (n,) m, densities (n,) kg/m^3."""
    rng = np.random.default_rng(seed)
    a = sc.radius
    r = a * np.sqrt(rng.uniform(0.05**2, 0.95**2, n))  # uniform in area, r/a in [0.05, 0.95]
    theta = rng.uniform(0.0, 2.0 * math.pi, n)
    z = a * rng.uniform(0.5, 4.0, n)
    pos = np.column_stack([r * np.cos(theta), r * np.sin(theta), z])
    dia = np.exp(rng.uniform(*np.log(DIAMETER_BAND), n))
    rho = np.full(n, sc.particle_density(100.0))
    return pos, dia, rho


def time_tracer(sc: Scenario, pos, dia, rho, tick: float, calls: int) -> dict:
    """One timed run: `calls` advance(tick) calls on fresh particles; wall (ns) and steps."""
    sim = Simulation(sc)
    sim.add_particles(pos, None, dia, rho)
    accepted, rejected = sim.accepted_steps, sim.rejected_steps
    t0 = time.perf_counter_ns()
    for _ in range(calls):
        sim.advance(tick)
    wall = time.perf_counter_ns() - t0
    accepted, rejected = sim.accepted_steps - accepted, sim.rejected_steps - rejected
    return {'wall_ns': wall, 'accepted': accepted, 'rejected': rejected,
            'ns_per_step': wall / (accepted + rejected), 'alive': sim.particles.n}


class Baseline:
    """The RK4 baseline on the particles' initial states in the flow of `sim`."""

    def __init__(self, sim: Simulation, pos, dia, rho, steps: int):
        sc = sim.scenario
        self.sim, self.steps = sim, steps
        self.state0 = np.ascontiguousarray(np.vstack([pos.T, sim.gas_velocity(pos).T]))
        self.inv_tau, self.re_per_speed = drag_coefficients(dia, rho, sc.viscosity,
                                                            sc.gas_density)
        self.h = stable_step(self.inv_tau)

    def run(self, schiller: bool, n: int | None = None) -> float:
        """ns per particle-step of one timed kernel call (on the first n particles)."""
        n = self.state0.shape[1] if n is None else n
        state = self.state0[:, :n].copy()
        t0 = time.perf_counter_ns()
        rk4_drag(self.sim, state, self.inv_tau[:n], self.re_per_speed[:n], schiller, self.h,
                 self.steps)
        return (time.perf_counter_ns() - t0) / (n * self.steps)

    def check(self, sc: Scenario, dia, rho, k: int = 200, seed: int = 1) -> float:
        """Largest relative difference of the baseline's dv/dt from `force_breakdown`'s (sc
        drag only, the engine's gas velocity) at k states with a random slip."""
        sim = self.sim
        x = self.state0[:3, :k].T
        u = sim.gas_velocity(x)
        v = u + np.random.default_rng(seed).normal(0.0, 1.0, (k, 3))
        zeros = np.zeros((k, 3))
        ref = force_breakdown(sc, u, np.zeros((k, 3, 3)), zeros, v, dia[:k],
                              rho[:k])['acceleration']
        schiller = sc['forces.drag_law'] == 'schiller_naumann'
        mine = np.array([drag_acceleration(sim._kind, sim._prm, sim._tab, sim._g,
                                           self.inv_tau[i], self.re_per_speed[i], schiller,
                                           *x[i], *v[i]) for i in range(k)])
        return float(np.max(np.linalg.norm(mine - ref, axis=1) / np.linalg.norm(ref, axis=1)))


def summary(values: list[float]) -> dict:
    """Median and min of the repetitions."""
    return {'median': float(np.median(values)), 'min': float(np.min(values))}


def engine_commit() -> str:
    """The checkout's commit, '+dirty' when the engine has uncommitted changes."""
    def git(*cmd):
        return subprocess.run(['git', '-C', str(REPO), *cmd], capture_output=True,
                              text=True).stdout.strip()
    dirty = git('status', '--porcelain', '--', 'particle_sim/engine', 'particle_sim/physics')
    return git('rev-parse', '--short', 'HEAD') + ('+dirty' if dirty else '')


def measure(args: argparse.Namespace) -> dict:
    """Every figure of one run, as the JSON object of `--json`."""
    modes = MODE_SETS[args.forces]
    sets = dict(parse_set(item) for item in args.set)
    scenarios = {mode: make_scenario(mode, args.n, sets) for mode in modes}
    stokes_sc = make_scenario('stokes', args.n)
    pos, dia, rho = make_particles(stokes_sc, args.n, args.seed)
    baseline = Baseline(Simulation(stokes_sc), pos, dia, rho, args.steps)
    check = {law: baseline.check(make_scenario(law, args.n), dia, rho) for law in LAWS}

    warm = min(args.n, 1000)  # compile or load numba's cache on a few particles, untimed
    baseline.run(False, warm)
    for mode in modes:
        time_tracer(scenarios[mode], pos[:warm], dia[:warm], rho[:warm], args.tick, 1)

    load_before = os.getloadavg()
    base_runs = {law: [] for law in LAWS}
    tracer_runs = {mode: [] for mode in modes}
    for _ in range(args.repeats):
        for law in LAWS:
            base_runs[law].append(baseline.run(law == 'schiller_naumann'))
        for mode in modes:
            tracer_runs[mode].append(time_tracer(scenarios[mode], pos, dia, rho, args.tick,
                                                 args.calls))
    load_after = os.getloadavg()

    base = {law: summary(runs) for law, runs in base_runs.items()}
    tracer = {}
    for mode, runs in tracer_runs.items():
        last = runs[-1]  # step counts are the same in every repetition (deterministic)
        fig = summary([r['ns_per_step'] for r in runs])
        law = scenarios[mode]['forces.drag_law']
        ratio = fig['median'] / base['stokes']['median']
        fig.update(ratio=ratio, ratio_min=fig['min'] / base['stokes']['min'],
                   target=MODES[mode][2], met=ratio <= MODES[mode][2],
                   ratio_same_law=fig['median'] / base[law]['median'], drag_law=law,
                   accepted=last['accepted'], rejected=last['rejected'],
                   steps_per_particle=(last['accepted'] + last['rejected']) / args.n,
                   left=args.n - last['alive'],
                   wall_s=float(np.median([r['wall_ns'] for r in runs])) * 1e-9)
        tracer[mode] = fig
    sc = scenarios[modes[0]]
    return {
        'baseline': base, 'tracer': tracer, 'baseline_check_max_rel': check,
        'n': args.n, 'calls': args.calls, 'tick_s': args.tick, 'steps': args.steps,
        'h_s': baseline.h, 'repeats': args.repeats, 'diameter_band_m': DIAMETER_BAND,
        'particle_density': float(rho[0]), 'gas_density': SRM_GAS_DENSITY,
        'tolerance': sc['tolerance'], 'max_step': sc['max_step'],
        'step_fraction': sc['step_fraction'], 'set': sets,
        'threads': numba.get_num_threads(), 'threading_layer': numba.threading_layer(),
        'cpus': os.cpu_count(), 'loadavg_before': load_before, 'loadavg_after': load_after,
        'engine': engine_commit(), 'date': datetime.datetime.now().isoformat(timespec='seconds'),
        'machine': platform.processor() or platform.machine(),
    }


def print_table(out: dict) -> None:
    """The figures of `measure` as a table."""
    band = '-'.join(f'{d * 1e6:g}' for d in out['diameter_band_m'])
    print(f'BV reference case ({REFERENCE.relative_to(REPO)}), gas.density '
          f'{out["gas_density"]:g} kg/m^3, N={out["n"]}, D log-uniform {band} um, rho_p '
          f'{out["particle_density"]:g} kg/m^3; engine {out["engine"]}')
    print(f'tracer: tolerance {out["tolerance"]:g}, max_step {out["max_step"]:g} s, '
          f'step_fraction {out["step_fraction"]:g}; {out["calls"]} x advance({out["tick_s"]:g} '
          f's); baseline: RK4 {out["steps"]} x h={out["h_s"]:.3g} s; {out["repeats"]} repeats')
    print(f'numba threads {out["threads"]} ({out["threading_layer"]}), {out["cpus"]} cpus, '
          f'load average (1/5/15 min) {"/".join(f"{v:.2f}" for v in out["loadavg_before"])} '
          f'before, {"/".join(f"{v:.2f}" for v in out["loadavg_after"])} after')
    print(f'{"ns per particle-step":<30} {"median":>8} {"min":>8} {"x base":>7} {"target":>7} '
          f'{"x law":>6} {"steps/particle":>15} {"rejected":>9} {"left":>6}')
    reference = out['baseline']['stokes']['median']
    for law, fig in out['baseline'].items():
        print(f'{"baseline RK4 (" + law + ")":<30} {fig["median"]:8.1f} {fig["min"]:8.1f} '
              f'{fig["median"] / reference:7.2f}')
    for mode, fig in out['tracer'].items():
        name = f'tracer {mode}' + (f' ({fig["drag_law"]})' if mode == 'all' else '')
        share = fig['rejected'] / (fig['accepted'] + fig['rejected'])
        print(f'{name:<30} {fig["median"]:8.1f} {fig["min"]:8.1f} {fig["ratio"]:7.2f} '
              f'{fig["target"]:6.1f}x {fig["ratio_same_law"]:6.2f} '
              f'{fig["steps_per_particle"]:15.1f} {share:9.1%} {fig["left"]:6d}  '
              f'{"met" if fig["met"] else "MISSED"}')
    check = out['baseline_check_max_rel']
    print('baseline dv/dt against force_breakdown (max relative): '
          + ', '.join(f'{law} {check[law]:.1e}' for law in LAWS))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--forces', choices=tuple(MODE_SETS), default='both',
                    help='drag: Stokes and Schiller-Naumann drag; all: every force; both: the '
                         'three (default)')
    ap.add_argument('--n', type=int, default=100_000, help='particles (default 100000)')
    ap.add_argument('--calls', type=int, default=3,
                    help='timed advance(tick) calls per tracer run (default 3)')
    ap.add_argument('--tick', type=float, default=1e-3,
                    help='simulated time per advance call, s (default 1e-3)')
    ap.add_argument('--steps', type=int, default=100,
                    help='fixed RK4 steps per particle in the baseline (default 100)')
    ap.add_argument('--repeats', type=int, default=5, help='timed repetitions (default 5)')
    ap.add_argument('--threads', type=int, default=0,
                    help='numba threads (default 0: numba default)')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                    help='parameter override for every tracer mode, e.g. --set tolerance=1e-6')
    ap.add_argument('--json', action='store_true', help='one JSON object on the last line')
    args = ap.parse_args(argv)
    if args.threads > 0:
        numba.set_num_threads(args.threads)
    out = measure(args)
    print_table(out)
    if args.json:
        print(json.dumps(out))
    return 0


if __name__ == '__main__':
    sys.exit(main())

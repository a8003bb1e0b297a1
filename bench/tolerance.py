"""Global error against the tolerance (docs/TRACER.md): the reference cases of
tests/test_tracer_tolerance.py, each particle to its fate at tolerances 1e-4 ... 1e-10.

    .venv/bin/python bench/tolerance.py [--chamber bv|srm] [--forces drag|all] [--json]

Error: distance / a of the fate (exit, wall, headwall) point from the engine's at tolerance
1e-13 (which tests/test_tracer_tolerance.py checks against scipy Radau to 1e-8 a). Steps: the
fate event's accepted steps. Prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from particle_sim.engine.simulation import Simulation
from particle_sim.physics.parameters import scenario
from particle_sim.physics.params_file import read_params_file

REPO = Path(__file__).resolve().parents[1]
OTHER_FORCES = ('faxen', 'virtual_mass', 'pressure_gradient', 'saffman', 'gravity')
SIZES = {'bv': (1e-6, 5e-6, 25e-6, 50e-6), 'srm': (10e-6, 100e-6, 500e-6)}
TOLERANCES = tuple(10.0**-k for k in range(4, 11))


def fate(chamber: str, forces: str, diameter: float, tolerance: float) -> dict:
    """The fate event of the case's particle (SPEC §6 fields, `steps`)."""
    name = 'bv_thesis.yaml' if chamber == 'bv' else 'srm_reference.yaml'
    params = read_params_file(REPO / 'msg_configs' / name)
    params.update({'forces.drag_law': 'schiller_naumann', 'tolerance': tolerance,
                   **{f'forces.{f}': forces == 'all' for f in OTHER_FORCES}})
    sim = Simulation(scenario(params))
    a = sim.scenario.radius
    r, z, ratio = (0.1, 0.001, 100.0) if chamber == 'bv' else (0.99, 0.1, 500.0)
    x0 = np.array([[r * a, 0.0, z * a]])
    sim.add_particles(x0, None, diameter, sim.scenario.particle_density(ratio))
    while sim.particles.n and sim.t < 10.0:
        events = sim.advance(0.01)
    (event,) = events.to_dicts()
    return event


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--chamber', choices=('bv', 'srm'), default='bv')
    ap.add_argument('--forces', choices=('drag', 'all'), default='drag')
    ap.add_argument('--json', action='store_true', help='one JSON object on the last line')
    args = ap.parse_args(argv)
    rows = []
    for d in SIZES[args.chamber]:
        ref = fate(args.chamber, args.forces, d, 1e-13)
        for tol in TOLERANCES:
            ev = fate(args.chamber, args.forces, d, tol)
            gap = np.linalg.norm([ev[c] - ref[c] for c in 'xyz']) / 0.1
            rows.append({'diameter_um': d * 1e6, 'tolerance': tol, 'fate': ev['type'],
                         'error_over_a': float(gap), 'steps': ev['steps'],
                         'rejected': ev['rejected']})
    print(f'{args.chamber}, {args.forces}: fate-point error / a (steps) against the engine at '
          f'tolerance 1e-13\n')
    print('| D (um) | ' + ' | '.join(f'{t:.0e}' for t in TOLERANCES) + ' |')
    print('| --- ' * (len(TOLERANCES) + 1) + '|')
    for d in SIZES[args.chamber]:
        cells = [f'{r["error_over_a"]:.1e} ({r["steps"]})' for r in rows
                 if r['diameter_um'] == d * 1e6]
        print(f'| {d * 1e6:g} | ' + ' | '.join(cells) + ' |')
    if args.json:
        print(json.dumps({'chamber': args.chamber, 'forces': args.forces, 'rows': rows}))
    return 0


if __name__ == '__main__':
    sys.exit(main())

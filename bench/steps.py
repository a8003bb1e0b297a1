"""The step budget (SPEC §7, issue 16): every BV reference particle to its fate, steps read from
`particle-sim run --until-done --events`, fate points against scipy Radau.

    .venv/bin/python bench/steps.py [--params msg_configs/bv_thesis.yaml] [--json]

Cases (docs/TRACER.md's): the BV reference with the SRM gas and "reaching the wall" at r/a =
0.99 (msg_configs/bv_thesis.yaml) with Schiller–Naumann drag; 1, 5, 25 and 50 um from r/a = 0.1
and 0.9 (z/a = 0.001, the gas velocity), drag only (every other force off) and every force, at
the file's tolerance. Each group is one `particle-sim
run` (a request file per start), so the figures are what a user gets. The fate point of each
particle is compared with Radau (rtol 1e-12) on the cylindrical equations
(`engine.reference`, form 'meridional'). Prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from particle_sim.engine.reference import reference_trajectory
from particle_sim.engine.simulation import Simulation
from particle_sim.physics.parameters import scenario
from particle_sim.physics.params_file import read_params_file

REPO = Path(__file__).resolve().parents[1]
SIZES = (1e-6, 5e-6, 25e-6, 50e-6)
STARTS = (0.1, 0.9)
OTHER_FORCES = ('faxen', 'virtual_mass', 'pressure_gradient', 'saffman', 'gravity')


def run_events(params: Path, r: float, forces: str, workdir: Path) -> list[dict]:
    """The fate events of `particle-sim run` for the four sizes from (r, 0, 0.001) a."""
    request = workdir / f'r{r}.yaml'
    sizes = ', '.join(f'{d:.1e}' for d in SIZES)
    request.write_text(f'{{count: 4, position: {{r: {r}, theta: 0.0, z: 0.001}}, '
                       f'diameter: [{sizes}], density_ratio: 100.0, label: steps}}\n')
    events = workdir / f'r{r}_{forces}.jsonl'
    cmd = [sys.executable, '-m', 'particle_sim.cli.main', 'run', '--params', str(params),
           '--request', str(request), '--until-done', '--events', str(events),
           '--set', 'forces.drag_law=schiller_naumann']
    for f in OTHER_FORCES:
        cmd += ['--set', f'forces.{f}={str(forces == "all").lower()}']
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    fates = [json.loads(line) for line in events.read_text().splitlines()]
    return [e for e in fates if e['type'] != 'injected']


def radau_gap(params: dict, event: dict, r: float) -> float:
    """Distance / a of the event's fate point from Radau's (rtol 1e-12, meridional form)."""
    sim = Simulation(scenario(params))
    a = sim.scenario.radius
    x0 = np.array([r * a, 0.0, 0.001 * a])
    ref = reference_trajectory(sim, x0, sim.gas_velocity(x0[None])[0], event['diameter'],
                               event['density'], 10.0, rtol=1e-12, form='meridional')
    if ref.fate != event['type']:
        return float('inf')
    return float(np.linalg.norm(ref.state_fate[:3] - [event[c] for c in 'xyz'])) / a


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--params', type=Path, default=REPO / 'msg_configs' / 'bv_thesis.yaml')
    ap.add_argument('--json', action='store_true', help='one JSON object on the last line')
    args = ap.parse_args(argv)
    base = read_params_file(args.params)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for forces in ('drag', 'all'):
            params = dict(base, **{f'forces.{f}': forces == 'all' for f in OTHER_FORCES},
                          **{'forces.drag_law': 'schiller_naumann'})
            for r in STARTS:
                for e in sorted(run_events(args.params, r, forces, Path(tmp)),
                                key=lambda e: e['diameter']):
                    rows.append({'forces': forces, 'r_over_a': r,
                                 'diameter_um': round(e['diameter'] * 1e6, 3),
                                 'fate': e['type'], 't': e['t'], 'steps': e['steps'],
                                 'rejected': e['rejected'],
                                 'radau_gap_over_a': radau_gap(params, e, r)})
    print(f"{args.params.name}, tolerance {base['tolerance']:g}:\n")
    print('| forces | r/a | D (um) | fate | t (s) | steps | rejected | fate point vs Radau / a |')
    print('| --- | --- | --- | --- | --- | --- | --- | --- |')
    for row in rows:
        print(f"| {row['forces']} | {row['r_over_a']} | {row['diameter_um']:g} | {row['fate']} | "
              f"{row['t']:.4f} | {row['steps']} | {row['rejected']} | "
              f"{row['radau_gap_over_a']:.1e} |")
    worst = max(row['steps'] for row in rows)
    print(f'\nmost steps: {worst} (budget 1 000)')
    if args.json:
        print(json.dumps({'params': str(args.params), 'tolerance': base['tolerance'],
                          'rows': rows, 'max_steps': worst}))
    return 0 if worst <= 1000 else 1


if __name__ == '__main__':
    sys.exit(main())

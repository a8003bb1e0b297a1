"""Shared by the sweep tests: a small BV sweep file, the CLI as a subprocess, rows read back."""

import subprocess
import sys
from pathlib import Path

import pyarrow.dataset as ds

REPO = Path(__file__).resolve().parents[1]
DRAG_ONLY = ('{faxen: false, virtual_mass: false, pressure_gradient: false, saffman: false, '
             'gravity: false}')
# 4 points x 400 particles in batches of 50 (32 tasks, ~0.2 s each on one core).
FOUR_POINTS = f"""params: {REPO / 'msg_configs' / 'bv_reference.yaml'}
set: {{gas.density: 0.3, wall_radius_ratio: 0.99, tolerance: 1.0e-6, forces: {DRAG_ONLY}}}
grid:
  bv.kappa: [0.03, 0.05]
  request.position.r: [0.2, 0.8]
request: {{count: 400, position: {{r: 0.5, z: 0.001}}, spread: {{r: 0.2, theta: 6.283}},
          diameter: {{min: 1.0e-6, max: 50.0e-6}}, label: faults}}
until_done: true
max_duration: 1.0
seed: 7
batch: 50
"""
TASKS = 32
SPEC_SUMMARY = ['bv.kappa', 'request.position.r', 'injected', 'wall_impact', 'headwall', 'exit',
                'invalid', 'still_live', 'confinement']


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def cli(*args, timeout=300, **kw):
    """`particle-sim ARGS` as a subprocess; Popen with kw['popen']."""
    cmd = [sys.executable, '-m', 'particle_sim.cli.main', *map(str, args)]
    if kw.pop('popen', False):
        return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                **kw)
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, **kw)


def rows(out: Path):
    """The fates dataset of a sweep directory, sorted by point and id (a pyarrow Table)."""
    table = ds.dataset(out / 'fates', format='parquet').to_table()
    return table.sort_by([('point', 'ascending'), ('id', 'ascending')])


def task_files(out: Path) -> int:
    return sum(p.is_file() for p in (out / 'fates').glob('point-*.parquet'))

"""`particle-sim sweep` and `threshold` on a local Dask cluster (127.0.0.1 only)."""

import csv

import pyarrow.parquet as pq
import pytest
from sweep_helpers import FOUR_POINTS, SPEC_SUMMARY, TASKS, cli, rows, task_files, write

from particle_sim.sweeps.runner import prepare
from particle_sim.sweeps.spec import load_sweep

pytestmark = pytest.mark.slow

EVENT_COLUMNS = ['type', 'id', 't', 'x', 'y', 'z', 'r_over_a', 'z_over_a', 'vx', 'vy', 'vz',
                 'diameter', 'density', 'label', 'steps', 'rejected',
                 # a wall contact's (null for the other fates)
                 'boundary', 'outcome', 'rebounds', 'normal_speed', 'tangential_speed',
                 'impact_angle', 'kinetic_energy', 'mass', 'guard']


@pytest.fixture(scope='module')
def one_worker(tmp_path_factory):
    """The four-point sweep on one local worker: (sweep file, output directory)."""
    tmp = tmp_path_factory.mktemp('one')
    sweep = write(tmp / 'four.yaml', FOUR_POINTS)
    out = cli('sweep', sweep, '--out', tmp / 'out', '--workers', 1)
    assert out.returncode == 0, out.stderr
    return sweep, tmp / 'out'


def test_columns_and_counts_are_spec_section_6(one_worker):
    _, out = one_worker
    table = rows(out)
    assert table.column_names == [*EVENT_COLUMNS, 'point', 'bv.kappa', 'request.position.r']
    with open(out / 'summary.csv') as fh:
        summary = list(csv.DictReader(fh))
    assert list(summary[0]) == SPEC_SUMMARY
    assert [(float(r['bv.kappa']), float(r['request.position.r'])) for r in summary] == [
        (0.03, 0.2), (0.03, 0.8), (0.05, 0.2), (0.05, 0.8)]
    points = table.column('point').to_pylist()
    ids = table.column('id').to_pylist()
    assert len(set(zip(points, ids, strict=True))) == len(ids)  # every fate once
    for k, r in enumerate(summary):
        mine = [i for p, i in zip(points, ids, strict=True) if p == k]
        assert all(0 <= i < 400 for i in mine)
        fates = sum(int(r[c]) for c in ('wall_impact', 'headwall', 'exit', 'invalid'))
        assert fates == len(mine) and fates + int(r['still_live']) == int(r['injected']) == 400
        known = sum(int(r[c]) for c in ('wall_impact', 'headwall', 'exit'))
        assert float(r['confinement']) == pytest.approx(int(r['exit']) / known)
    assert set(table.column('type').to_pylist()) <= {'wall_impact', 'headwall', 'exit'}
    assert set(table.column('label').to_pylist()) == {'faults'}
    assert min(table.column('steps').to_pylist()) > 0
    assert task_files(out) == TASKS


def test_two_workers_give_identical_rows(one_worker, tmp_path):
    sweep, ref = one_worker
    out = cli('sweep', sweep, '--out', tmp_path / 'out', '--workers', 2)
    assert out.returncode == 0, out.stderr
    assert rows(tmp_path / 'out').equals(rows(ref))
    assert (tmp_path / 'out' / 'summary.csv').read_text() == (ref / 'summary.csv').read_text()


def test_an_existing_sweep_is_refused_without_resume(one_worker):
    sweep, ref = one_worker
    before = (ref / 'summary.csv').read_text()
    out = cli('sweep', sweep, '--out', ref, '--workers', 1)
    assert out.returncode == 2 and '--resume' in out.stderr
    assert (ref / 'summary.csv').read_text() == before


def test_a_failing_task_is_reported_by_point_and_the_others_complete(one_worker, tmp_path):
    sweep_path, ref = one_worker
    out_dir = tmp_path / 'out'
    fates = prepare(out_dir, load_sweep(sweep_path), resume=False)
    (fates / 'point-000002-batch-0003.parquet').mkdir()  # the task cannot write its file
    out = cli('sweep', sweep_path, '--out', out_dir, '--workers', 1, '--resume')
    assert out.returncode == 1
    assert 'point 2 (bv.kappa=0.05, request.position.r=0.2) failed' in out.stderr
    assert 'IsADirectoryError' in out.stderr or 'Directory' in out.stderr
    with open(out_dir / 'summary.csv') as fh:
        assert len(list(csv.DictReader(fh))) == 3
    assert task_files(out_dir) == TASKS - 1
    assert not list(fates.glob('.*'))  # no temporaries left behind
    for path in (ref / 'fates').glob('point-00000[013]-*.parquet'):
        assert pq.read_table(fates / path.name).equals(pq.read_table(path))


THRESHOLD = f"""params: {FOUR_POINTS.split(chr(10))[0].split(': ', 1)[1]}
set: {{gas.density: 0.3, wall_radius_ratio: 0.99, tolerance: 1.0e-6,
      forces: {{faxen: false, virtual_mass: false, pressure_gradient: false, saffman: false,
               gravity: false}}}}
grid:
  request.position.r: [0.1, 0.9]
request: {{position: {{r: 0.1, theta: 0.0, z: 0.001}}}}
until_done: true
max_duration: 0.4
threshold: {{min: 1.0e-6, max: 100.0e-6, precision: 0.1e-6}}
"""


def test_threshold_bisects_the_critical_diameter(tmp_path):
    sweep = write(tmp_path / 'threshold.yaml', THRESHOLD)
    out = cli('threshold', sweep, '--out', tmp_path / 'out', '--workers', 2)
    assert out.returncode == 0, out.stderr
    with open(tmp_path / 'out' / 'thresholds.csv') as fh:
        table = list(csv.DictReader(fh))
    assert list(table[0]) == ['request.position.r', 'critical_diameter', 'lower', 'upper',
                              'evaluations']
    for row, grid in zip(table, ((34e-6, 36e-6), (32e-6, 34e-6)), strict=True):
        low, high = float(row['lower']), float(row['upper'])
        assert float(row['critical_diameter']) == high
        assert 0 < high - low <= 0.1e-6
        assert grid[0] < high <= grid[1]  # inside the studies' 2 um grid bracket
        assert int(row['evaluations']) == 2 + 10 + 8
    assert (tmp_path / 'out' / 'thresholds.png').stat().st_size > 0


def test_threshold_reports_a_bracket_that_holds_no_answer(tmp_path):
    sweep = write(tmp_path / 'threshold.yaml', THRESHOLD.replace(
        'min: 1.0e-6, max: 100.0e-6', 'min: 1.0e-6, max: 20.0e-6'))
    out = cli('threshold', sweep, '--out', tmp_path / 'out', '--workers', 1)
    assert out.returncode == 1
    assert 'threshold.max 2e-05 m does not reach the wall' in out.stderr
    with open(tmp_path / 'out' / 'thresholds.csv') as fh:
        assert all(row['critical_diameter'] == '' for row in csv.DictReader(fh))

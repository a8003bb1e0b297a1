"""Sweep files (SPEC §6) are validated before anything runs, with the field named."""

import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from particle_sim.engine.critical_diameter import Bracket, end_problem, monotone_violations
from particle_sim.sweeps.spec import MAX_POINTS, SweepError, load_sweep
from particle_sim.sweeps.tasks import task_seed

REPO = Path(__file__).resolve().parents[1]
BV = REPO / 'msg_configs' / 'bv_reference.yaml'
BASE = f"""params: {BV}
set: {{gas.density: 0.3}}
request: {{count: 10, position: {{r: 0.1, z: 0.001}}, diameter: 25e-6}}
"""


def sweep_file(tmp_path, grid: str, extra: str = '') -> Path:
    path = tmp_path / 'sweep.yaml'
    path.write_text(BASE + f'grid: {grid}\n' + extra)
    return path


def refused(tmp_path, grid: str, extra: str = '', **kw) -> SweepError:
    with pytest.raises(SweepError) as info:
        load_sweep(sweep_file(tmp_path, grid, extra), **kw)
    return info.value


def test_a_valid_sweep_has_every_combination_in_key_order(tmp_path):
    sweep = load_sweep(sweep_file(tmp_path, '{bv.kappa: [0.01, 0.1], request.position.r: '
                                             '[0.1, 0.5, 0.9]}'))
    assert [tuple(p.values.values()) for p in sweep.points] == [
        (0.01, 0.1), (0.01, 0.5), (0.01, 0.9), (0.1, 0.1), (0.1, 0.5), (0.1, 0.9)]
    p = sweep.points[4]
    assert p.params['bv.kappa'] == 0.1 and p.params['gas.density'] == 0.3
    assert p.request['position']['r'] == 0.5 and p.request['diameter'] == 25e-6  # YAML 1.2
    assert p.request['count'] == 10


@pytest.mark.parametrize('grid, field, words', [
    ('{bv.kapa: [0.1]}', 'grid.bv.kapa', 'unknown parameter'),
    ('{request.colour: [1]}', 'request.colour', 'unknown'),
    ('{bv.kappa: []}', 'grid.bv.kappa', 'non-empty list'),
    ('{bv.kappa: 0.05}', 'grid.bv.kappa', 'non-empty list'),
    ('{bv.kappa: [0.05, 2.0]}', 'grid.bv.kappa[1]', 'above the maximum'),
    ('{forces.drag_law: [stokes, newton]}', 'grid.forces.drag_law[1]', 'not one of'),
    ('{request.position.r: [0.5, 1.5]}', 'request.position.r', 'grid point 1'),
    ('{request.count: [0]}', 'request.count', ''),
    ('{seed: [1, 2]}', 'grid.seed[0]', "sweep's own"),
    ('[]', 'grid', 'mapping'),
])
def test_bad_grids_name_the_field(tmp_path, grid, field, words):
    exc = refused(tmp_path, grid)
    assert exc.field == field, str(exc)
    assert words in exc.reason


def test_bad_top_level_keys_and_values(tmp_path):
    assert refused(tmp_path, '{bv.kappa: [0.05]}', 'colour: red\n').field == 'colour'
    assert refused(tmp_path, '{bv.kappa: [0.05]}', 'duration: -1.0\n').field == 'duration'
    assert refused(tmp_path, '{bv.kappa: [0.05]}',
                   'threshold: {min: 5.0e-5, max: 1.0e-5, precision: 1.0e-7}\n'
                   ).field == 'threshold.min'
    assert refused(tmp_path, '{bv.kappa: [0.05]}', 'seed: -3\n').field == 'seed'
    path = tmp_path / 'nobase.yaml'
    path.write_text('params: nowhere.yaml\ngrid: {bv.kappa: [0.05]}\n')
    with pytest.raises(SweepError, match='nowhere.yaml') as info:
        load_sweep(path)
    assert info.value.field == 'params'


def test_a_grid_over_the_limit_needs_yes(tmp_path):
    values = ', '.join(str(1.0 + 0.5 * k) for k in range(MAX_POINTS + 1))
    exc = refused(tmp_path, f'{{publish_rate: [{values}]}}')
    assert exc.field == 'grid' and '--yes' in exc.reason
    assert len(load_sweep(sweep_file(tmp_path, f'{{publish_rate: [{values}]}}'),
                          yes=True).points) == MAX_POINTS + 1


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def test_an_unreachable_scheduler_fails_within_the_timeout_naming_the_address(tmp_path):
    address = f'tcp://127.0.0.1:{free_port()}'
    started = time.monotonic()
    out = subprocess.run([sys.executable, '-m', 'particle_sim.cli.main', 'sweep',
                          str(sweep_file(tmp_path, '{bv.kappa: [0.05]}')), '--out',
                          str(tmp_path / 'out'), '--scheduler', address, '--timeout', '2'],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert address in out.stderr and '--scheduler' in out.stderr
    assert time.monotonic() - started < 60
    assert not (tmp_path / 'out').exists()  # nothing ran, nothing written


def test_a_bad_file_fails_before_a_cluster_starts(tmp_path):
    out = subprocess.run([sys.executable, '-m', 'particle_sim.cli.main', 'sweep',
                          str(sweep_file(tmp_path, '{bv.kappa: [9.0]}')), '--out',
                          str(tmp_path / 'out')], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2
    assert 'grid.bv.kappa[0]' in out.stderr and 'above the maximum' in out.stderr
    assert not (tmp_path / 'out').exists()


def test_task_seeds_depend_on_the_identity_only():
    assert task_seed(0, 3, 1) == task_seed(0, 3, 1)
    assert len({task_seed(0, 3, 1), task_seed(0, 1, 3), task_seed(1, 3, 1),
                task_seed(0, 3)}) == 4


def test_bracket_ends_and_monotonicity_are_checked():
    assert end_problem(1e-6, 1e-4, True, True).startswith('threshold.min')
    assert end_problem(1e-6, 1e-4, False, False).startswith('threshold.max')
    assert end_problem(1e-6, 1e-4, False, True) is None
    b = Bracket(30e-6, 31e-6, 9)
    assert Bracket(0.25, 0.5, 9).narrowed(True) == Bracket(0.25, 0.375, 10)
    assert Bracket(0.25, 0.5, 9).narrowed(False) == Bracket(0.375, 0.5, 10)
    assert monotone_violations(b, [10e-6, 20e-6, 40e-6], [False, False, True]) == []
    assert monotone_violations(b, [10e-6, 20e-6, 40e-6], [False, True, True]) == [20e-6]
    assert monotone_violations(b, [31e-6, 40e-6], [True, False]) == [40e-6]
    assert Bracket(1e-6, 100e-6, 0).steps_to(0.1e-6) == 10


def test_threshold_rows_and_problems():
    from particle_sim.sweeps.tasks import Bisection
    from particle_sim.sweeps.threshold import PointThreshold

    clean = PointThreshold(0, Bisection(Bracket(30e-6, 30.05e-6, 20)))
    assert clean.row() == [30.05e-6, 30e-6, 30.05e-6, 20] and clean.problem() is None
    bumpy = PointThreshold(1, Bisection(Bracket(30e-6, 30.05e-6, 20), violations=(40e-6,)))
    assert 'not monotone' in bumpy.problem() and '4e-05 m' in bumpy.problem()
    assert bumpy.row() == clean.row()  # the bisection's answer is kept, and reported
    empty = PointThreshold(2, Bisection(Bracket(1e-6, 2e-5, 2), problem='threshold.max ...'))
    assert empty.problem() == 'threshold.max ...'
    assert all(v != v for v in empty.row()[:3]) and empty.row()[3] == 2

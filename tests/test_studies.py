"""Qualitative findings of thesis chapters 3-5 that the studies (and so the engine) must keep.

Reduced grids; every assertion names the thesis figure. Where we disagree with the thesis the
test pins our result and says so (REPRODUCTION.md explains why)."""

import argparse
import math

import numpy as np
import pytest

from particle_sim.cli import study_cmd
from particle_sim.engine.critical_diameter import Start, reaches_wall
from particle_sim.engine.simulation import Simulation
from particle_sim.studies import bv_trajectories as bvt
from particle_sim.studies import flow_profiles, srm_forces, srm_trajectories
from particle_sim.studies.common import WALL_REACHED, start_points
from particle_sim.studies.sweeps import critical_diameters, select, threshold_diameter

UM = 1e-6


def _row(rows, d_um, **match):
    return select(rows, diameter_um=d_um, **match)[0]


def test_fig3_3_mantle_and_swirl_peak(tmp_path):
    s = flow_profiles.fig3_3(tmp_path)
    assert abs(s['mantle_r_over_a'] - 1 / math.sqrt(2)) < 0.01  # thesis §3.2.5: r = 0.707
    assert s['u_theta_peak_r_over_a'] < 0.3  # peaks near the axis, inside the inner vortex
    assert (tmp_path / 'fig3_3.png').stat().st_size > 0
    assert (tmp_path / 'fig3_3.csv').read_text().startswith('r_over_a,')


def test_fig5_5_small_exit_large_reach_wall_reading_b():
    rows = bvt.bv_sweep('B', r0=(0.1,), diameters=(1 * UM, 10 * UM, 40 * UM, 50 * UM))
    assert _row(rows, 1)['fate'] == 'exit'  # 1 um from r = 0.1 exits (thesis §5.2)
    assert _row(rows, 1)['max_r_over_a'] < 0.15  # and follows the inner vortex
    assert _row(rows, 50)['max_r_over_a'] >= WALL_REACHED  # 50 um reaches the wall
    assert _row(rows, 50)['fate'] == 'wall_impact'  # the engine's event at wall_radius_ratio a
    assert _row(rows, 50)['z_at_wall_over_a'] < 0.01  # close to the headwall (thesis 0.00378)
    assert _row(rows, 10)['max_r_over_a'] < _row(rows, 40)['max_r_over_a']


def test_fig5_5_reading_a_keeps_50um_confined():
    rows = bvt.bv_sweep('A', r0=(0.1, 0.9), diameters=(50 * UM,))
    assert all(row['fate'] == 'exit' and row['max_r_over_a'] < 0.95 for row in rows)


def test_fig5_6_kappa_0_05_threshold_near_34um():
    rows = bvt.bv_sweep('B', r0=(0.1,), diameters=tuple(d * UM for d in range(28, 44, 2)))
    assert 30.0 <= threshold_diameter(rows) <= 40.0  # thesis: > 34 um impact


def test_fig5_6_critical_diameter_bisected_to_0_1_um_inside_the_grid_bracket():
    rows = bvt.bv_sweep('B', r0=(0.1,), diameters=tuple(d * UM for d in range(28, 44, 2)))
    grid = threshold_diameter(rows)
    sc = bvt._builder('B', **bvt._overrides(0.05))
    (found,) = critical_diameters(sc, [rows], bvt.Z0, bvt.T_END)
    assert grid - 2 < found <= grid
    start = Start(tuple(start_points(sc, np.array([0.1]), bvt.Z0)[0]), (0.0, 0.0, 0.0),
                  sc.particle_density(100.0))
    start = Start(start.position, tuple(Simulation(sc).gas_velocity(
        np.array([start.position]))[0]), start.density)
    below, at = reaches_wall(sc, [start, start], [(found - 0.1) * UM, found * UM],
                             bvt.T_END * sc.flow_time())
    assert at and not below


def test_fig5_6_lower_kappa_drives_particles_to_the_wall():
    d = (20 * UM,)
    low = bvt.bv_sweep('B', r0=(0.1,), diameters=d, kappa=0.01)[0]
    ref = bvt.bv_sweep('B', r0=(0.1,), diameters=d, kappa=0.05)[0]
    high = bvt.bv_sweep('B', r0=(0.1,), diameters=(46 * UM,), kappa=0.1)[0]
    assert low['max_r_over_a'] >= WALL_REACHED > ref['max_r_over_a']
    assert high['max_r_over_a'] < WALL_REACHED  # kappa = 0.1: < 50 um stay confined


def test_fig5_8_denser_particles_reach_the_wall():
    rows = bvt.bv_sweep('B', r0=(0.1,), diameters=(20 * UM, 46 * UM),
                        density_ratios=(10.0, 100.0, 500.0))
    assert _row(rows, 20, density_ratio=500.0)['max_r_over_a'] >= WALL_REACHED  # thesis 15 um
    assert _row(rows, 20, density_ratio=100.0)['max_r_over_a'] < WALL_REACHED  # thesis 32 um
    assert _row(rows, 46, density_ratio=10.0)['max_r_over_a'] < WALL_REACHED  # < 50 confined


def test_fig5_9_initial_axial_velocity_has_little_effect():
    rows = bvt.bv_sweep('B', r0=(0.1,), diameters=(25 * UM,),
                        axial_velocities=(1.0, 100.0))
    r = [row['max_r_over_a'] for row in rows]
    assert abs(r[0] - r[1]) < 0.05


def test_fig4_2_4_3_drag_dominates_fast_gravity_matters_slow(tmp_path):
    fast = srm_forces.fig4_2(tmp_path)['median_force_N'][10.0]
    slow = srm_forces.fig4_3(tmp_path)['median_force_N'][0.1]
    assert fast['drag'] > 100 * fast['gravity']
    assert slow['gravity'] > 0.5 * slow['drag']
    assert slow['gravity'] > 10 * slow['pressure_gradient']  # gravity takes the surface role


def test_fig4_4_crossover_pinned_disagrees_with_thesis(tmp_path):
    s = srm_forces.fig4_4(tmp_path, re_inj=(10.0, 30.0, 60.0, 100.0))
    # Our flow-lag drag crosses gravity near Re_inj ~ 95 (thesis: 17.7): REPRODUCTION.md.
    assert 70.0 < s['crossover_flow_lag_drag'] < 100.0
    assert math.isnan(s['crossover_full_drag'])  # the full drag carries the weight
    assert s['drag_over_gravity_at_10'] >= 1.0


def test_fig4_5_tracer_follows_streamline_heavier_exit_nearer_axis():
    rows, _ = srm_trajectories.srm_run(1.0, 0.1, (10 * UM, 200 * UM))
    small, big = sorted(rows, key=lambda r: r['diameter_um'])
    # psi = z sin(pi r^2 / 2) is conserved by a tracer: r(z = 20) from (0.99, 0.1)
    r_tracer = math.sqrt(2 / math.pi * math.asin(0.1 * math.sin(math.pi / 2 * 0.99**2) / 20))
    assert small['fate'] == 'exit' and abs(small['final_r_over_a'] - r_tracer) < 0.005
    assert big['fate'] == 'exit' and big['final_r_over_a'] < small['final_r_over_a']


def test_srm_transverse_gravity_sends_large_particles_to_the_wall():
    rows = srm_trajectories.exit_radii(0.01, (10 * UM, 100 * UM), 500.0, (0.1,), 'transverse')
    small, big = sorted(rows, key=lambda r: r['diameter_um'])
    assert small['fate'] == 'exit' and small['final_r_over_a'] < 0.1
    assert big['fate'] == 'wall_impact'


def test_srm_axial_gravity_low_wall_velocity_returns_large_to_headwall():
    rows, _ = srm_trajectories.srm_run(0.01, 0.1, (10 * UM, 100 * UM))
    small, big = sorted(rows, key=lambda r: r['diameter_um'])
    assert small['fate'] == 'exit' and big['fate'] == 'headwall'


def test_cli_study_unknown_name_and_one_figure(tmp_path, capsys):
    ap = argparse.ArgumentParser()
    study_cmd.add_parser(ap.add_subparsers())
    args = ap.parse_args(['study', 'nope', '--out', str(tmp_path), '--no-progress'])
    assert args.func(args) == 2
    args = ap.parse_args(['study', 'srm_profiles', '--out', str(tmp_path), '--no-progress'])
    assert args.func(args) == 0
    assert (tmp_path / 'srm_profiles.png').exists() and (tmp_path / 'srm_profiles.csv').exists()


def test_study_all_in_worker_processes_writes_what_each_study_writes_alone(tmp_path, capsys):
    """`study all` runs the studies in two processes: every study's PNG and CSV, the same CSV
    bytes as the study run alone in this process, and --jobs 0 refused by name."""
    from particle_sim.studies.registry import STUDIES

    ap = argparse.ArgumentParser()
    study_cmd.add_parser(ap.add_subparsers())
    args = ap.parse_args(['study', 'all', '--jobs', '0', '--out', str(tmp_path), '--no-progress'])
    assert args.func(args) == 2 and 'jobs' in capsys.readouterr().err
    args = ap.parse_args(['study', 'all', '--jobs', '2', '--out', str(tmp_path / 'all'),
                          '--no-progress'])
    assert args.func(args) == 0
    for name in STUDIES:
        assert (tmp_path / 'all' / f'{name}.png').stat().st_size > 0, name
    for name in ('fig3_3', 'fig4_1'):
        STUDIES[name](tmp_path / 'alone')
        assert (tmp_path / 'all' / f'{name}.csv').read_bytes() == \
            (tmp_path / 'alone' / f'{name}.csv').read_bytes()


@pytest.mark.parametrize('eps', [0.001, 0.01])
def test_srm_profiles_viscous_close_to_taylor_culick(tmp_path, eps):
    s = flow_profiles.srm_profiles(tmp_path, epsilons=(0.0, eps))
    tc, visc = s['u_z_axis_over_z'][0.0], s['u_z_axis_over_z'][eps]
    assert abs(tc - np.pi) < 1e-9 and 0 < visc - tc < 5 * eps * tc

"""Error control: the global error follows `tolerance`, the default meets 1e-5 a over the whole
residence, and the tight reference agrees with an independent solver (scipy Radau).

Reference cases: the BV with the SRM gas (msg_configs/bv_thesis.yaml, Schiller–Naumann) from
r/a = 0.1, z/a = 0.001 (thesis Fig. 5-4), and the SRM reference from the burning surface
(r/a = 0.99, z/a = 0.1, density ratio 500), with the gas velocity; drag only and all forces.
The reference trajectory is the engine at tolerance 1e-13, itself checked against Radau.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from conftest import REPO

from particle_sim.engine.reference import reference_trajectory
from particle_sim.engine.simulation import Simulation
from particle_sim.physics.parameters import scenario
from particle_sim.physics.params_file import read_params_file

OTHER_FORCES = ('faxen', 'virtual_mass', 'pressure_gradient', 'saffman', 'gravity')
SAMPLE_TIMES = (0.002, 0.005, 0.01, 0.02, 0.05)  # s, where the trajectories are compared
TIGHT = 1e-13  # at 1e-12 the 5 um particle with every force is 1.0e-8 a off (docs/TRACER.md)
BV_SIZES = (1e-6, 5e-6, 25e-6, 50e-6)
SRM_SIZES = (10e-6, 100e-6, 500e-6)


def case_params(chamber: str, forces: str, **over) -> dict:
    name = 'bv_thesis.yaml' if chamber == 'bv' else 'srm_reference.yaml'
    params = read_params_file(REPO / 'msg_configs' / name)
    params['forces.drag_law'] = 'schiller_naumann'
    for f in OTHER_FORCES:
        params[f'forces.{f}'] = forces == 'all'
    params.update(over)
    return params


def start(sim: Simulation, chamber: str, diameter: float):
    """(position m, velocity m/s, diameter m, density kg/m^3) of the case's particle."""
    sc = sim.scenario
    a = sc.radius
    r, z, ratio = (0.1, 0.001, 100.0) if chamber == 'bv' else (0.99, 0.1, 500.0)
    x0 = np.array([r * a, 0.0, z * a])
    return x0, sim.gas_velocity(x0[None])[0], diameter, sc.particle_density(ratio)


@functools.cache
def trajectory(chamber: str, forces: str, diameter: float, tolerance: float | None,
               max_step: float | None = None):
    """The engine's positions (k, 3) m at SAMPLE_TIMES before the fate, the fate event, and the
    particle's accepted steps. `tolerance`, `max_step` None: the scenario's defaults."""
    over = {k: v for k, v in (('tolerance', tolerance), ('max_step', max_step)) if v is not None}
    sim = Simulation(scenario(case_params(chamber, forces, **over)))
    x0, v0, _, density = start(sim, chamber, diameter)
    sim.add_particles(x0[None], v0[None], diameter, density)
    positions = []
    for t in (*SAMPLE_TIMES, 10.0):
        while sim.particles.n and sim.t < t * (1 - 1e-12):
            events = sim.advance(min(0.01, t - sim.t))
            if len(events):
                (fate,) = events.to_dicts()
                return np.array(positions), fate
        if sim.particles.n:
            positions.append(sim.particles.state[:3, 0].copy())
    raise AssertionError('the particle is still live after 10 s')


def error(chamber: str, forces: str, diameter: float, tolerance: float | None,
          max_step: float | None = None) -> float:
    """Largest distance / a from the tight reference: at the sample times and the fate point."""
    pos, fate = trajectory(chamber, forces, diameter, tolerance, max_step)
    ref_pos, ref_fate = trajectory(chamber, forces, diameter, TIGHT, max_step)
    assert fate['type'] == ref_fate['type']
    k = min(len(pos), len(ref_pos))
    where = np.array([[fate[c] for c in 'xyz']])
    ref_where = np.array([[ref_fate[c] for c in 'xyz']])
    gaps = np.linalg.norm(np.vstack([pos[:k], where]) - np.vstack([ref_pos[:k], ref_where]),
                          axis=1)
    return float(gaps.max()) / scenario(case_params(chamber, forces)).radius


CASES = ([('bv', f, d) for f in ('drag', 'all') for d in BV_SIZES]
         + [('srm', f, d) for f in ('drag', 'all') for d in SRM_SIZES])


@pytest.mark.parametrize(('chamber', 'forces', 'diameter'), CASES)
def test_the_default_is_within_1e5_a_over_the_whole_residence(chamber, forces, diameter):
    """Default settings (tolerance, max_step): within 1e-5 a of the converged trajectory at
    every sample time and at the fate (exit, wall or headwall) point."""
    assert error(chamber, forces, diameter, None) < 1e-5


@functools.cache
def radau_case(chamber: str, forces: str, diameter: float):
    """scipy Radau (rtol 1e-12) on the cylindrical equations, independent of the tracer."""
    sim = Simulation(scenario(case_params(chamber, forces)))
    x0, v0, d, rho = start(sim, chamber, diameter)
    return reference_trajectory(sim, x0, v0, d, rho, 10.0, times=SAMPLE_TIMES, rtol=1e-12,
                                form='meridional')


def radau_error(chamber: str, forces: str, diameter: float, tolerance: float) -> float:
    """Largest distance / a from Radau at the sample times and the fate point."""
    pos, fate = trajectory(chamber, forces, diameter, tolerance, 1.0)
    radau = radau_case(chamber, forces, diameter)
    assert fate['type'] == radau.fate
    k = min(len(pos), len(radau.t))
    gaps = np.linalg.norm(pos[:k] - radau.state[:k, :3], axis=1).tolist()
    gaps.append(np.linalg.norm(radau.state_fate[:3] - [fate[c] for c in 'xyz']))
    return max(gaps) / scenario(case_params(chamber, forces)).radius


@pytest.mark.parametrize(('chamber', 'forces', 'diameter'), CASES)
def test_the_global_error_falls_with_the_tolerance(chamber, forces, diameter):
    """Over tolerances 1e-4 ... 1e-11 (max_step 1 s: the tolerance alone sets the step) the
    error against Radau falls at least 5x over every three decades and is below 1e-6 a at
    1e-11, for every size. Not at every decade: a BV trajectory's error is the early errors
    stretched by the axial flow (u_z grows with z), and the Saffman lift, which goes as
    |curl u|^(1/2), is not smooth where the vorticity vanishes near the headwall, so from
    1e-8 on the 5-50 um errors fall 2-8x per decade, not 10^(4/5) (docs/TRACER.md)."""
    tolerances = [10.0**-k for k in range(4, 12)]
    errors = [radau_error(chamber, forces, diameter, tol) for tol in tolerances]
    assert all(d < a / 5 for a, d in zip(errors, errors[3:], strict=False)), errors
    assert errors[-1] < 1e-6, errors


@pytest.mark.parametrize(('chamber', 'forces', 'diameter', 't_end'), [
    ('bv', 'drag', 1e-6, 0.005), ('bv', 'all', 5e-6, 0.005), ('bv', 'drag', 25e-6, 0.02),
    ('bv', 'all', 50e-6, 1.0), ('srm', 'all', 100e-6, 1.0)])
def test_the_tight_reference_agrees_with_radau(chamber, forces, diameter, t_end):
    """The engine at tolerance 1e-13 against scipy Radau (rtol 1e-11, independent right-hand
    side on the exact flow profiles): positions within 1e-8 a, fates alike."""
    sim = Simulation(scenario(case_params(chamber, forces)))
    x0, v0, d, rho = start(sim, chamber, diameter)
    times = [t for t in SAMPLE_TIMES if t < t_end] + [t_end]
    radau = reference_trajectory(sim, x0, v0, d, rho, t_end, times=times, rtol=1e-11)
    pos, fate = trajectory(chamber, forces, diameter, TIGHT)
    k = min(len(radau.t), len(pos))
    assert k > 0
    assert np.abs(radau.state[:k, :3] - pos[:k]).max() < 1e-8 * 0.1
    if radau.fate != 'alive':
        assert fate['type'] == radau.fate
        assert np.abs(radau.state_fate[:3] - [fate[c] for c in 'xyz']).max() < 1e-8 * 0.1
        assert fate['t'] == pytest.approx(radau.t_fate, rel=1e-8)


@pytest.mark.parametrize('diameter', BV_SIZES)
def test_looser_tolerance_takes_fewer_steps(diameter):
    """The fate events' `steps`: tolerance 1e-5 takes several times fewer than 1e-9."""
    (_, loose), (_, tight) = (trajectory('bv', 'drag', diameter, tol) for tol in (1e-5, 1e-9))
    assert loose['steps'] > 0
    assert tight['steps'] > 3 * loose['steps']

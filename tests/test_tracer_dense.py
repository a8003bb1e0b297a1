"""The tracer runs past the end of each advance and publishes its dense output (docs/TRACER.md,
"Dense output"): a particle's steps do not depend on how its time is split into advances, the
state at an advance's end is the one an exact step to it would give (to well within the
trajectory's own error), and the remembered step is dropped whenever it no longer holds.

Cases: the BV reference (msg_configs/bv_thesis.yaml with every force, Schiller–Naumann) from
r/a = 0.1, z/a = 0.001, as in tests/test_tracer_tolerance.py.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_tracer_tolerance import BV_SIZES, case_params, start

from particle_sim.engine import stepper
from particle_sim.engine.simulation import Simulation
from particle_sim.physics.forces import particle_coefficients
from particle_sim.physics.parameters import scenario


def released(diameter: float, **over) -> Simulation:
    sim = Simulation(scenario(case_params('bv', 'all', **over)))
    x0, v0, d, rho = start(sim, 'bv', diameter)
    sim.add_particles(x0[None], v0[None], d, rho)
    return sim


def run(sim: Simulation, interval: float, end: float) -> np.ndarray:
    """The state (6,) at `end` (s), advancing in `interval`s."""
    for _ in sim.run(end, interval):
        pass
    assert sim.particles.n == 1
    return sim.particles.state[:, 0].copy()


@pytest.mark.parametrize('diameter', BV_SIZES)
def test_the_steps_do_not_depend_on_how_the_time_is_split(diameter):
    """20 ms in 2 000 advances of 10 us (several a step) or in 10 of 2 ms: the same accepted
    steps and, to round-off, the same state (the step cut at every advance's end took one step
    an advance, and the two states differed by up to 4e-7 a)."""
    fine, coarse = released(diameter), released(diameter)
    a = fine.scenario.radius
    x_fine, x_coarse = run(fine, 1e-5, 0.02), run(coarse, 2e-3, 0.02)
    assert fine.particles.steps[0] == coarse.particles.steps[0] < 500
    assert np.abs(x_fine[:3] - x_coarse[:3]).max() < 1e-12 * a
    assert np.abs(x_fine[3:] - x_coarse[3:]).max() < 1e-9  # m/s


@pytest.mark.parametrize('diameter', BV_SIZES)
def test_the_dense_output_is_what_an_exact_step_to_the_advance_end_gives(diameter):
    """At every advance's end inside a step (50 ms in advances of 37 us), the dense output
    against one method step from the step's start to that time: within 2e-8 a (measured
    8.9e-9 a at most, at 50 um; the trajectory's own error at the default tolerance is 1e-7 to
    1e-6 a, docs/TRACER.md)."""
    sim = released(diameter)
    a = sim.scenario.radius
    ps = sim.particles
    coef = particle_coefficients(ps.diameter[0], ps.density[0], sim._c)
    worst, inside = 0.0, 0
    while sim.t < 0.05 and ps.n:
        sim.advance(3.7e-5)
        if not ps.n or ps.lead[0] <= 0.0:
            continue
        m = ps.memo[0]
        frame = (int(m[stepper.M_FORM]), m[stepper.M_PHI], m[stepper.M_RN], m[stepper.M_SPIN],
                 m[stepper.M_STRAIN], m[stepper.M_SHEAR])
        tau = m[stepper.M_H] - ps.lead[0]
        exact = stepper.etd_step(
            sim._kind, sim._prm, sim._tab, sim._g, coef, sim._c, m[stepper.M_LAM], frame, tau,
            tuple(m[stepper.M_N1:stepper.M_N1 + 6]),
            tuple(m[stepper.M_START:stepper.M_START + 6]))[0]
        dense = stepper._dense(ps.memo, 0, tau)
        worst = max(worst, np.abs(np.subtract(exact[:3], dense[:3])).max() / a)
        inside += 1
    assert inside > 300
    assert worst < 2e-8


def test_a_state_written_from_outside_or_a_change_of_physics_starts_afresh():
    """The memory holds only while the state is the one the last advance left and the physics
    is the same: a particle moved by hand goes on from where it was put, and a parameter
    change drops every particle's remembered step."""
    sim = released(5e-6)
    a = sim.scenario.radius
    sim.advance(1e-3)
    assert sim.particles.lead[0] >= 0.0
    moved = sim.particles.state[:, 0].copy()
    moved[2] += 0.5 * a
    sim.particles.state[:, 0] = moved
    sim.advance(1e-6)
    assert abs(sim.particles.state[2, 0] - moved[2]) < 1e-3 * a  # not back on the old path
    sim.update({'forces.gravity': False})
    assert (sim.particles.lead[:sim.particles.n] < 0.0).all()
    sim.advance(1e-3)
    assert sim.particles.n == 1 and sim.particles.lead[0] >= 0.0


def test_the_memory_follows_the_particles_that_stay_when_others_are_removed():
    """Each particle's memory (its remembered step, what its next step starts from) moves with
    it when others are removed: the particles that stay, among others removed between
    advances, and one added after the removal, take the same steps to the same states, bit for
    bit, as the same particles traced without the others."""
    def particles(sim, sizes, dr):
        a = sim.scenario.radius
        pos = np.array([[(0.1 + dr) * a, 0.0, 0.001 * a] for _ in sizes])
        pos[:, 0] += np.arange(len(sizes)) * 0.05 * a
        return pos, sim.gas_velocity(pos), np.array(sizes)

    sizes = (1e-6, 5e-6, 25e-6, 50e-6)
    alone = Simulation(scenario(case_params('bv', 'all')))
    crowd = Simulation(scenario(case_params('bv', 'all')))
    density = alone.scenario.particle_density(100.0)
    kept, kept_v, kept_d = particles(alone, sizes, 0.0)
    others, others_v, others_d = particles(crowd, sizes, 0.02)
    alone.add_particles(kept, kept_v, kept_d, density)
    for k in range(len(sizes)):  # the others between them
        crowd.add_particles(kept[k:k + 1], kept_v[k:k + 1], kept_d[k:k + 1], density)
        crowd.add_particles(others[k:k + 1], others_v[k:k + 1], others_d[k:k + 1], density)
    stays = np.arange(2 * len(sizes)) % 2 == 0
    late = particles(alone, (10e-6,), 0.3)
    for sim in (alone, crowd):
        for _ in range(5):
            sim.advance(3.7e-5)
    assert (crowd.particles.lead[:crowd.particles.n] > 0.0).any()  # memories in use
    crowd.particles.remove(~stays)
    for sim in (alone, crowd):
        sim.add_particles(*late, density)
        for _ in range(20):
            sim.advance(3.7e-5)
    a_ps, c_ps = alone.particles, crowd.particles
    assert a_ps.n == c_ps.n == len(sizes) + 1
    np.testing.assert_array_equal(c_ps.steps[:c_ps.n], a_ps.steps[:a_ps.n])
    np.testing.assert_array_equal(c_ps.state[:, :c_ps.n], a_ps.state[:, :a_ps.n])
    np.testing.assert_array_equal(c_ps.memo[:c_ps.n], a_ps.memo[:a_ps.n])

"""Numerical guards of the engine: particles on the axis and at the wall, steps far too large for
a particle, and non-finite states, which remove that one particle with an `invalid` event and
leave the rest of the set untouched (bit for bit); the particle set's removal and labels; and
the tracer's kernel allocating nothing per particle."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO

from particle_sim.engine.events import EVENT_TYPES
from particle_sim.engine.simulation import Simulation
from particle_sim.engine.stepper import INVALID
from particle_sim.physics.parameters import scenario
from particle_sim.physics.params_file import read_params_file

CHAMBERS = ('bv_reference.yaml', 'srm_reference.yaml')
DIAMETERS = np.geomspace(1e-6, 500e-6, 8)  # m


def make_sim(params_file: str, **overrides) -> Simulation:
    params = read_params_file(REPO / 'msg_configs' / params_file)
    params.update(overrides)
    return Simulation(scenario(params), seed=1)


def check_sound(sim: Simulation, batch) -> None:
    """No invalid event, finite states, live particles inside, events on their boundary."""
    sc = sim.scenario
    a, length = sc.radius, sc.length
    assert batch.count(INVALID) == 0
    assert np.all(np.isfinite(batch.state))
    ps = sim.particles
    live = ps.state[:, :ps.n]
    assert np.all(np.isfinite(live))
    assert np.all(np.hypot(live[0], live[1]) < sc['wall_radius_ratio'] * a)
    assert np.all((live[2] > 0.0) & (live[2] < length))
    for event in batch.to_dicts():
        expected = {'wall_impact': ('r_over_a', sc['wall_radius_ratio']),
                    'headwall': ('z_over_a', 0.0),
                    'exit': ('z_over_a', sc.length_ratio)}[event['type']]
        assert event[expected[0]] == pytest.approx(expected[1], abs=1e-6)


@pytest.mark.parametrize('params_file', CHAMBERS)
def test_particles_on_the_axis_stay_on_it(params_file):
    """r = 0 exactly: the profiles are regular in s = r^2 (no 1/r), and by symmetry the gas
    and every force have no radial or azimuthal part there."""
    sim = make_sim(params_file)
    k = len(DIAMETERS)
    z = np.linspace(0.2, 0.8, k) * sim.scenario.length
    sim.add_particles(np.column_stack([np.zeros(k), np.zeros(k), z]), None, DIAMETERS, 1000.0)
    for _ in range(20):
        batch = sim.advance(1e-3)
        check_sound(sim, batch)
        ps = sim.particles
        assert np.all(ps.state[[0, 1, 3, 4], :ps.n] == 0.0)


@pytest.mark.parametrize('params_file', CHAMBERS)
def test_particles_a_hair_inside_the_wall(params_file):
    """r = 0.999999 a at rest and with the gas velocity: a wall impact at r = a or a particle
    still inside, never a non-finite state."""
    sim = make_sim(params_file)
    k = len(DIAMETERS)
    a = sim.scenario.radius
    theta = np.linspace(0.0, 2.0 * np.pi, k, endpoint=False)
    r = 0.999999 * a
    positions = np.column_stack([r * np.cos(theta), r * np.sin(theta),
                                 np.full(k, 0.5 * sim.scenario.length)])
    sim.add_particles(positions, None, DIAMETERS, 1000.0, label='fluid')
    sim.add_particles(positions, np.zeros((k, 3)), DIAMETERS, 1000.0, label='rest')
    seen = 0
    for _ in range(20):
        batch = sim.advance(1e-3)
        check_sound(sim, batch)
        seen += len(batch)
    assert seen + sim.particles.n == 2 * k


@pytest.mark.parametrize('tolerance', [1e-8, 1e-1])
@pytest.mark.parametrize('params_file', CHAMBERS)
def test_a_step_far_too_large_is_still_stable(params_file, tolerance):
    """max_step = 1 s (the largest the parameter allows) for 1..500 um: tau_p spans ~1e-7 to
    0.1 s, so lambda h reaches 1e7 for the smallest; the exponential integrator takes the drag
    exactly, so nothing blows up. At the default tolerance the error control keeps the step
    inside the flow's scale; at the loosest (1e-1) a step can carry a particle far out of the
    chamber: the stepper retries it shorter until it is finite and its crossing is located on
    the boundary."""
    sim = make_sim(params_file, max_step=1.0, tolerance=tolerance)
    rng = np.random.default_rng(3)
    k = 40
    sc = sim.scenario
    r = sc.radius * np.sqrt(rng.uniform(0.0, 0.98, k))
    theta = rng.uniform(0.0, 2.0 * np.pi, k)
    positions = np.column_stack([r * np.cos(theta), r * np.sin(theta),
                                 rng.uniform(0.05, 0.95, k) * sc.length])
    diameters = np.geomspace(1e-6, 500e-6, k)
    sim.add_particles(positions, None, diameters, 1000.0)
    seen = 0
    for dt in (1e-4, 1e-3, 1e-2, 1e-1, 1.0):
        batch = sim.advance(dt)
        check_sound(sim, batch)
        seen += len(batch)
    assert seen + sim.particles.n == k


CASES = [(where, bad) for where in ('position', 'velocity', 'state array', 'diameter', 'density')
         for bad in (np.nan, np.inf, -np.inf)]


def _five(sim: Simulation):
    sc = sim.scenario
    x = np.linspace(-0.5, 0.5, 5) * sc.radius
    positions = np.column_stack([x, 0.1 * x, np.full(5, 0.3 * sc.length)])
    return positions, None, np.geomspace(1e-6, 100e-6, 5), np.full(5, 1000.0)


@pytest.mark.parametrize(('where', 'bad'), CASES)
@pytest.mark.parametrize('params_file', CHAMBERS)
def test_a_non_finite_particle_alone_becomes_invalid(params_file, where, bad):
    """A non-finite value in one particle (given to add_particles or written into the state
    array): that particle leaves with one `invalid` event, the other four move exactly as in a
    set without it."""
    sim, reference = make_sim(params_file), make_sim(params_file)
    positions, _, diameters, densities = _five(sim)
    velocities = sim.gas_velocity(positions)
    reference.add_particles(np.delete(positions, 2, 0), np.delete(velocities, 2, 0),
                            np.delete(diameters, 2), np.delete(densities, 2))
    positions, velocities = positions.copy(), velocities.copy()
    diameters, densities = diameters.copy(), densities.copy()
    if where == 'position':
        positions[2, 0] = bad
    elif where == 'velocity':
        velocities[2, 2] = bad
    elif where == 'diameter':
        diameters[2] = bad
    elif where == 'density':
        densities[2] = bad
    ids = sim.add_particles(positions, velocities, diameters, densities, label='mixed')
    if where == 'state array':
        sim.particles.state[4, 2] = bad
    batch = sim.advance(1e-4)
    ref_batch = reference.advance(1e-4)
    assert batch.count(INVALID) == 1
    invalid = [e for e in batch.to_dicts() if e['type'] == EVENT_TYPES[INVALID]]
    assert [e['id'] for e in invalid] == [int(ids[2])] and invalid[0]['label'] == 'mixed'
    others = [e for e in batch.to_dicts() if e['type'] != EVENT_TYPES[INVALID]]
    ref_ids = {j: int(i) for j, i in enumerate(np.delete(ids, 2))}  # reference id -> id
    assert [(e['type'], e['id'], e['t'], e['x']) for e in others] == [
        (e['type'], ref_ids[e['id']], e['t'], e['x']) for e in ref_batch.to_dicts()]
    ps, ref = sim.particles, reference.particles
    assert ps.n == ref.n
    assert np.array_equal(ps.state[:, :ps.n], ref.state[:, :ref.n])
    assert [int(i) for i in ps.ids[:ps.n]] == [ref_ids[int(i)] for i in ref.ids[:ref.n]]
    for _ in range(5):
        check_sound(sim, sim.advance(1e-4))


def test_labels_of_particles_gone_are_forgotten():
    """A stream of unique labels does not grow the label table without bound."""
    from particle_sim.engine.particles import MAX_LABELS, CapacityError, ParticleSet

    ps = ParticleSet(max_particles=10 * MAX_LABELS)
    one = np.zeros((1, 3))
    ps.add(one, one, np.array([1e-6]), np.array([1.0]), 'kept', 0.0)
    for k in range(3 * MAX_LABELS):
        ps.add(one, one, np.array([1e-6]), np.array([1.0]), f'label-{k}', 0.0)
        ps.remove(np.arange(ps.n) == ps.n - 1)  # the new particle leaves again
    assert len(ps.labels) <= MAX_LABELS
    assert ps.labels[ps.label[0]] == 'kept'
    for k in range(MAX_LABELS - 1):  # now fill the table with live particles
        ps.add(one, one, np.array([1e-6]), np.array([1.0]), f'live-{k}', 0.0)
    with pytest.raises(CapacityError) as err:
        ps.add(one, one, np.array([1e-6]), np.array([1.0]), 'one too many', 0.0)
    assert err.value.field == 'label'


def test_removal_keeps_the_others_whole_and_in_order():
    """`ParticleSet.remove` compacts in place: every array of the particles that stay, the
    tracer's memory among them, is what it was, in the same order."""
    from particle_sim.engine.particles import ParticleSet

    rng = np.random.default_rng(3)
    ps = ParticleSet(max_particles=1000)
    n = 300
    ps.add(rng.random((n, 3)), rng.random((n, 3)), rng.random(n), rng.random(n), 'a', 0.0)
    ps.add(rng.random((5, 3)), rng.random((5, 3)), rng.random(5), rng.random(5), 'b', 1.0)
    n = ps.n
    fields = [name for name in ps._PER_PARTICLE if name not in ('diameter', 'density')]
    for name in fields:  # give every per-particle array distinct values
        arr = getattr(ps, name)
        arr[:n] = (rng.random(arr[:n].shape) * 1000).astype(arr.dtype)
    before = {name: getattr(ps, name)[:n].copy() for name in ps._PER_PARTICLE}
    state = ps.state[:, :n].copy()
    gone = rng.random(n) < 0.3
    gone[0] = gone[-1] = True
    ps.remove(gone)
    assert ps.n == n - gone.sum()
    np.testing.assert_array_equal(ps.state[:, :ps.n], state[:, ~gone])
    for name, arr in before.items():
        np.testing.assert_array_equal(getattr(ps, name)[:ps.n], arr[~gone], err_msg=name)
    ps.remove(np.zeros(ps.n, bool))  # nothing gone: nothing moves
    np.testing.assert_array_equal(ps.state[:, :ps.n], state[:, ~gone])
    ps.remove(np.ones(ps.n, bool))
    assert ps.n == 0


NRT_PROBE = """
import json, sys
import numpy as np
from numba.core.runtime import rtsys
from particle_sim.engine.simulation import Simulation
from particle_sim.physics.parameters import scenario
from particle_sim.physics.params_file import read_params_file
counts = {}
for n in (100, 1000):
    sim = Simulation(scenario(read_params_file(sys.argv[1])), seed=1)
    a, length = sim.scenario.radius, sim.scenario.length
    rng = np.random.default_rng(n)
    r, theta, z = a * rng.uniform(0.1, 0.9, n), rng.uniform(0, 6.3, n), rng.uniform(0.1, 0.9, n)
    pos = np.column_stack([r * np.cos(theta), r * np.sin(theta), z * length])
    sim.add_particles(pos, None, np.geomspace(1e-6, 5e-5, n), 1000.0)
    sim.advance(1e-4)
    before = rtsys.get_allocation_stats()
    for _ in range(3):
        sim.advance(1e-4)
    after = rtsys.get_allocation_stats()
    counts[n] = [after.alloc - before.alloc, after.free - before.free]
print(json.dumps(counts))
"""


@pytest.mark.parametrize('params_file', CHAMBERS)
def test_the_tracer_allocates_nothing_per_particle(params_file):
    """numba's runtime allocations in an advance (its parallel loop's own) do not grow with the
    particles, and each is freed: the tracer keeps its per-particle work in registers and
    tuples (an array made per particle or step would be an allocation each, and slow). Counted
    with NUMBA_NRT_STATS in a fresh process, on 100 and 1 000 particles."""
    done = subprocess.run([sys.executable, '-c', NRT_PROBE,
                           str(REPO / 'msg_configs' / params_file)],
                          capture_output=True, text=True, timeout=600,
                          env=dict(os.environ, NUMBA_NRT_STATS='1'))
    assert done.returncode == 0, done.stderr
    counts = json.loads(done.stdout.strip().splitlines()[-1])
    (alloc_small, free_small), (alloc_large, free_large) = counts['100'], counts['1000']
    assert alloc_small == alloc_large
    assert free_small == alloc_small and free_large == alloc_large

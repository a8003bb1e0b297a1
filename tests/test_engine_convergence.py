"""Convergence of the exponential RK stepper: fourth order at fixed steps, stiff stability,
located events, determinism. (Convergence with the tolerance: test_tracer_tolerance.py.)"""

import numba
import numpy as np
import pytest

from particle_sim.engine import simulation
from particle_sim.engine.request import parse_request
from particle_sim.engine.simulation import Simulation
from particle_sim.physics.parameters import scenario

BV_HEAVY_GAS = {'chamber': 'bv', 'gas.density': 0.3}
THESIS_BV_MODEL = {'forces.drag_law': 'stokes', 'forces.faxen': False,
                   'forces.virtual_mass': False, 'forces.pressure_gradient': False,
                   'forces.saffman': False, 'forces.gravity': False}


def fixed_steps(h):
    """Parameters for steps of h s: the loosest tolerance, which these cases never reach."""
    return {'max_step': h, 'tolerance': 1e-1}


def run_fixed_step(params, start, diameter, density, t_end, h):
    """State after t_end with fixed steps h, from rest (a particle injected with the gas
    velocity has zero slip, where Schiller-Naumann's Re^0.687 is not smooth in time)."""
    sim = Simulation(scenario({**params, **fixed_steps(h)}))
    sim.add_particles(start, [[0.0, 0.0, 0.0]], diameter, density)
    events = sim.advance(t_end)
    assert len(events) == 0, 'the convergence case must stay inside the chamber'
    return sim.particles.state[:, 0].copy()


def test_fourth_order_with_all_forces():
    """Error ~ step^4: halving the step divides the error by ~16 (all forces, BV)."""
    a = 0.1
    start = [[0.3 * a, 0.05 * a, 0.5 * a]]
    diameter, density = 100e-6, 300.0  # tau_p ~ 5.6 ms ~ 3 flow times: non-stiff
    t_end = 4e-4
    ref = run_fixed_step(BV_HEAVY_GAS, start, diameter, density, t_end, t_end / 640)
    errors = [np.linalg.norm(run_fixed_step(BV_HEAVY_GAS, start, diameter, density, t_end,
                                            t_end / n)[:3] - ref[:3]) for n in (10, 20, 40)]
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert all(12.0 < q < 20.0 for q in ratios), (errors, ratios)


@pytest.mark.parametrize('diameter', [1e-6, 10e-6, 100e-6, 500e-6])
@pytest.mark.parametrize('ratio', [10.0, 1000.0])
def test_stable_and_converged_over_the_thesis_range(diameter, ratio):
    """From 1 to 500 um and density ratio 10 to 1000 (tau_p from 6 ns to 0.4 s), fixed steps
    up to ~10^4 response times are stable, and the error against a fine reference falls with
    the step, below 1e-4 a at h = 1e-5 s."""
    sc = scenario(BV_HEAVY_GAS)
    density = sc.particle_density(ratio)
    start = [[0.4 * sc.radius, 0.0, 1.0 * sc.radius]]

    def where(step):
        sim = Simulation(scenario({**BV_HEAVY_GAS, **fixed_steps(step)}))
        sim.add_particles(start, None, diameter, density)
        events = sim.advance(1e-3)
        state = events.state[0, :3] if len(events) else sim.particles.state[:3, 0]
        assert np.all(np.isfinite(state))
        return state, len(events)

    ref, n_ref = where(1.25e-6)
    errors = []
    for step in (4e-5, 2e-5, 1e-5):
        pos, n = where(step)
        assert n == n_ref
        errors.append(np.linalg.norm(pos - ref))
    assert errors[2] < 1e-4 * sc.radius, errors
    assert errors[2] < errors[0], errors


# Neither flow carries gas into the wall, so wall impacts come from inertia or gravity: a
# horizontal SRM at low wall velocity (U_w = 0.01 m/s), aluminium particles settling on the wall.
SETTLING_SRM = {'chamber': 'srm', 'srm.wall_velocity': 0.01, 'gravity': [0.0, -9.81, 0.0]}


def located_event(case, diameter, tolerance, forces):
    params = {'chamber': 'bv'} if case == 'exit' else SETTLING_SRM
    sc = scenario({**params, 'tolerance': tolerance, **forces})
    a = sc.radius
    sim = Simulation(sc)
    if case == 'exit':
        sim.add_particles([[0.5 * a, 0.0, 0.001 * a]], None, diameter,
                          sc.particle_density(100.0))
    else:
        sim.add_particles([[0.0, -0.5 * a, 2.0 * a]], None, diameter, 2700.0)
    (ev,) = sim.advance(0.2 if case == 'exit' else 5.0).to_dicts()
    assert ev['type'] == case
    if case == 'exit':
        assert ev['z_over_a'] == pytest.approx(sc.length_ratio, abs=1e-12)
    else:
        assert ev['r_over_a'] == pytest.approx(1.0, abs=1e-12)
    return ev


EVENT_CASES = [('exit', 1e-6), ('exit', 25e-6), ('exit', 50e-6),
               ('wall_impact', 25e-6), ('wall_impact', 50e-6)]


@pytest.mark.parametrize(('case', 'diameter'), EVENT_CASES)
def test_event_time_and_place_follow_the_tolerance_with_all_forces(diameter, case):
    """All forces on: the event's time and 3-D position move by < 1e-4 (relative, and 1e-5 a)
    from the default tolerance (1e-9) to 1e-13, and by no more from 100x tighter."""
    e1, e2, e3 = (located_event(case, diameter, tol, {}) for tol in (1e-9, 1e-11, 1e-13))
    moved = [np.linalg.norm([a[c] - b[c] for c in 'xyz']) for a, b in ((e1, e3), (e2, e3))]
    assert moved[0] < 1e-5 * 0.1 and moved[1] <= moved[0], moved
    assert abs(e1['t'] - e3['t']) < 1e-4 * e3['t']
    assert abs(e2['t'] - e3['t']) <= abs(e1['t'] - e3['t'])


@pytest.mark.parametrize(('case', 'diameter'), EVENT_CASES)
def test_event_position_converges_thesis_model(diameter, case):
    """With the thesis's trajectory models (Stokes drag only in the BV, plus gravity in the SRM)
    the event's 3-D position moves by < 1e-5 a from the default tolerance (1e-9) to 100x
    tighter. (After ~100 swirl revolutions the azimuth at the BV exit is the hardest number to
    converge.)"""
    model = THESIS_BV_MODEL if case == 'exit' else {**THESIS_BV_MODEL, 'forces.gravity': True}
    e1, e2 = (located_event(case, diameter, tol, model) for tol in (1e-9, 1e-11))
    moved = np.linalg.norm([e1[c] - e2[c] for c in 'xyz'])
    assert moved < 1e-5 * 0.1
    assert abs(e1['t'] - e2['t']) < 1e-5 * e1['t']


def test_surface_contact_moves_the_wall_in_by_the_radius():
    sc = scenario({**SETTLING_SRM, 'wall_contact': 'surface'})
    sim = Simulation(sc)
    d = 50e-6
    sim.add_particles([[0.0, -0.5 * sc.radius, 2.0 * sc.radius]], None, d, 2700.0)
    (ev,) = sim.advance(5.0).to_dicts()
    assert ev['type'] == 'wall_impact'
    assert ev['r_over_a'] == pytest.approx(1.0 - d / (2 * sc.radius), abs=1e-12)


def test_deterministic_for_a_seed():
    def run():
        sim = Simulation(scenario({'chamber': 'bv', 'seed': 7}))
        req = parse_request('{"count": 200, "spread": {"r": 0.1, "theta": 6.283, "z": 0.0},'
                            ' "diameter": {"min": 1e-6, "max": 5e-5}}', sim.request_defaults())
        sim.inject(req)
        events = sim.advance(0.02)
        return sim.particles.state[:, :sim.particles.n].copy(), events.t.copy()

    (s1, t1), (s2, t2) = run(), run()
    assert np.array_equal(s1, s2) and np.array_equal(t1, t2)
    assert len(s1[0]) > 0


def test_the_result_does_not_depend_on_the_threads_or_their_tasks(monkeypatch):
    """The advance kernel's particles are independent: one thread, two with a fixed share each
    (chunk size 0) and two taking ADVANCE_CHUNK-particle tasks give the same states, events and
    steps, bit for bit."""
    tasks = simulation.ADVANCE_CHUNK  # read before run() patches it

    def run(threads, chunk):
        monkeypatch.setattr(simulation, 'ADVANCE_CHUNK', chunk)
        sim = Simulation(scenario({'chamber': 'bv', 'seed': 7}))
        sim.inject(parse_request('{"count": 300, "position": {"r": 0.5, "z": 0.01}, '
                                 '"spread": {"r": 0.8, "theta": 6.283, "z": 0.0}, '
                                 '"diameter": {"min": 1e-6, "max": 5e-5}}',
                                 sim.request_defaults()))
        before = numba.get_num_threads()
        numba.set_num_threads(threads)
        try:
            events = [sim.advance(0.01) for _ in range(5)]
        finally:
            numba.set_num_threads(before)
        ps = sim.particles
        return (ps.state[:, :ps.n].copy(), ps.steps[:ps.n].copy(),
                np.concatenate([e.t for e in events]), np.concatenate([e.ids for e in events]))

    reference = run(1, 0)
    assert len(reference[2]) > 0 and reference[0].shape[1] > 0
    threads = min(2, numba.config.NUMBA_NUM_THREADS)
    for chunk in (0, tasks, 1):
        for a, b in zip(reference, run(threads, chunk), strict=True):
            assert np.array_equal(a, b)


def test_wall_radius_ratio_sets_where_the_wall_is():
    sc = scenario({**SETTLING_SRM, 'wall_radius_ratio': 0.9})
    sim = Simulation(sc)
    sim.add_particles([[0.0, -0.5 * sc.radius, 2.0 * sc.radius]], None, 50e-6, 2700.0)
    (ev,) = sim.advance(5.0).to_dicts()
    assert ev['type'] == 'wall_impact'
    assert ev['r_over_a'] == pytest.approx(0.9, abs=1e-12)

"""Rebounds inside the step (engine.stepper with engine.walls): reflection at the located
contact, restitution, the Zeno guard, and exact re-simulation of a bag with rebounds."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO

from particle_sim.engine.simulation import Simulation
from particle_sim.physics.forces import FORCE_NAMES
from particle_sim.physics.parameters import scenario
from particle_sim.physics.params_file import read_params_file
from particle_sim.recording.resimulate import resimulate

NO_FORCES = {f'forces.{name}': False for name in FORCE_NAMES}
# Still gas and no force: a particle flies straight between contacts (ballistic).
BALLISTIC = {'chamber': 'bv', 'bv.inlet_velocity': 0.0, 'gas.density': 1.0, **NO_FORCES}


def rebounding(restitution: float = 1.0, friction: float = 0.0, **extra) -> Simulation:
    walls = {f'walls.{w}.{k}': v for w in ('side', 'headwall')
             for k, v in (('model', 'rebound'), ('restitution', restitution),
                          ('friction', friction))}
    return Simulation(scenario({**BALLISTIC, **walls, 'walls.max_rebounds': 1000, **extra}))


def events_of(sim: Simulation, end: float, every: float = 0.01) -> list[dict]:
    return [e for b in sim.run(end, every, until_done=True) for e in b.to_dicts()]


def departure_angle(event: dict) -> float:
    """Angle (rad) of the velocity after a rebound from the inward normal."""
    if event['boundary'] == 'side':
        r = math.hypot(event['x'], event['y'])
        inward = np.array([-event['x'] / r, -event['y'] / r, 0.0])
    else:
        inward = np.array([0.0, 0.0, 1.0])
    after = np.array([event['vx_after'], event['vy_after'], event['vz_after']])
    return math.acos(after @ inward / np.linalg.norm(after))


def test_elastic_rebounds_keep_the_speed_and_mirror_the_angle():
    """e = 1, mu = 0, no forces: each bounce keeps the speed to round-off and leaves at the
    angle of incidence; over dozens of side-wall and headwall bounces the speed stays what it
    was to the tracer's tolerance (in the meridional form a straight flight is integrated, with
    its centrifugal and Coriolis terms, not exact), and in the plane every side-wall chord
    meets the wall at the same angle (a circle's chords)."""
    sim = rebounding()
    v0 = np.array([7.0, 3.0, -0.4])
    sim.add_particles([[0.02, -0.01, 0.2]], v0[None, :], 30e-6, 1000.0)
    events = events_of(sim, 2.0)
    bounces = [e for e in events if e['type'] == 'rebound']
    assert events[-1]['type'] == 'exit'
    assert sum(e['boundary'] == 'side' for e in bounces) >= 40
    assert sum(e['boundary'] == 'headwall' for e in bounces) == 1
    speed = np.linalg.norm(v0)
    tolerance = sim.scenario['tolerance']
    for e in bounces:
        v_in, v_out = (np.linalg.norm([e[f'vx{key}'], e[f'vy{key}'], e[f'vz{key}']])
                       for key in ('', '_after'))
        assert v_out == pytest.approx(v_in, rel=1e-14)
        assert v_in == pytest.approx(speed, rel=tolerance)
        assert departure_angle(e) == pytest.approx(e['impact_angle'], abs=1e-9)
    side = [e for e in bounces if e['boundary'] == 'side']
    planar = [math.atan2(math.hypot(e['vx'] * e['y'] - e['vy'] * e['x'], 0.0),
                         e['vx'] * e['x'] + e['vy'] * e['y']) for e in side]
    np.testing.assert_allclose(planar, planar[0], atol=1e-9)
    assert [e['rebounds'] for e in bounces] == list(range(len(bounces)))


def test_restitution_halves_the_normal_speed_at_each_bounce():
    """e = 0.5 in the plane: a chord leaves and meets the circle at the same normal speed, so
    the normal speed of successive side-wall impacts halves, the tangential speed stays."""
    sim = rebounding(restitution=0.5, **{'walls.max_rebounds': 12})
    sim.add_particles([[0.03, 0.0, 0.25]], np.array([[2.0, 5.0, 0.0]]), 30e-6, 1000.0)
    events = events_of(sim, 5.0, every=0.5)
    bounces = [e for e in events if e['type'] == 'rebound']
    assert len(bounces) == 12
    normal = np.array([e['normal_speed'] for e in bounces])
    np.testing.assert_allclose(normal[1:] / normal[:-1], 0.5, rtol=1e-9)
    tangential = np.array([e['tangential_speed'] for e in bounces])
    np.testing.assert_allclose(tangential, tangential[0], rtol=sim.scenario['tolerance'])
    (last,) = [e for e in events if e['type'] == 'wall_impact']
    assert (last['outcome'], last['guard'], last['rebounds']) == ('stick', 'max_rebounds', 12)


def test_friction_scales_the_tangential_speed():
    sim = rebounding(restitution=1.0, friction=0.25, **{'walls.max_rebounds': 3})
    sim.add_particles([[0.0, 0.0, 0.25]], np.array([[3.0, 0.0, 4.0]]), 30e-6, 1000.0)
    first = next(e for e in events_of(sim, 1.0) if e['type'] == 'rebound')
    assert first['vz_after'] == pytest.approx(0.75 * 4.0, rel=1e-14)
    assert math.hypot(first['vx_after'], first['vy_after']) == pytest.approx(3.0, rel=1e-12)


@pytest.mark.parametrize('contact', ['centre', 'surface'])
def test_contact_is_located_to_the_tolerance(contact):
    """The first contact of a ballistic particle against the exact crossing of the contact
    cylinder (r = r_wall, or r_wall - D/2 for surface contact) and plane (z = 0, or D/2)."""
    d = 80e-6
    sim = rebounding(**{'walls.contact': contact, 'wall_radius_ratio': 0.99})
    p0, v0 = np.array([0.01, 0.02, 0.3]), np.array([6.0, -2.0, -0.9])
    sim.add_particles([p0], v0[None, :], d, 1000.0)
    events = events_of(sim, 1.0)
    side, head = (next(e for e in events if e.get('boundary') == b) for b in ('side', 'headwall'))
    sc = sim.scenario
    inset = 0.5 * d if contact == 'surface' else 0.0
    r_contact = 0.99 * sc.radius - inset
    a2, b2 = v0[:2] @ v0[:2], 2 * p0[:2] @ v0[:2]
    t_side = (-b2 + math.sqrt(b2 * b2 - 4 * a2 * (p0[:2] @ p0[:2] - r_contact**2))) / (2 * a2)
    tol = sc['tolerance'] * sc.radius  # the tracer's position tolerance, m
    assert side['t'] == pytest.approx(t_side, abs=tol / np.linalg.norm(v0))
    assert math.hypot(side['x'], side['y']) == pytest.approx(r_contact, abs=tol)
    assert head['z'] == pytest.approx(inset, abs=tol)


@pytest.mark.parametrize('max_rebounds, guard', [(100, 'normal_speed'), (10, 'max_rebounds')])
def test_zeno_guard_ends_a_corner_particle_as_stick_in_bounded_steps(max_rebounds, guard):
    """Gravity into the headwall-side corner and e = 0.5 on both walls: the bounces shrink
    without end (Zeno). The particle sticks, when the speed it would leave with falls below
    the error control's resolution (tolerance x 1 m/s here: still gas, no drag) or at
    max_rebounds, whichever comes first, within a bounded number of steps."""
    sim = rebounding(restitution=0.5, **{'forces.gravity': True, 'gravity': [40.0, 0.0, -40.0],
                                         'walls.max_rebounds': max_rebounds})
    sim.add_particles([[0.095, 0.0, 0.004]], np.zeros((1, 3)), 50e-6, 1000.0)
    events = events_of(sim, 1.0, every=0.05)
    fate = events[-1]
    assert fate['type'] in ('wall_impact', 'headwall')
    assert (fate['outcome'], fate['guard']) == ('stick', guard)
    bounces = [e for e in events if e['type'] == 'rebound']
    assert [e['rebounds'] for e in bounces] == list(range(fate['rebounds']))
    assert {e['boundary'] for e in bounces} == {'side', 'headwall'}
    if guard == 'max_rebounds':
        assert fate['rebounds'] == max_rebounds
    else:
        assert 20 < fate['rebounds'] < max_rebounds
        assert 0.5 * fate['normal_speed'] < sim.scenario['tolerance'] * 1.0
    # steps: those the flight needs at max_step (1e-4 s), and a few per bounce
    assert fate['steps'] <= fate['t'] / sim.scenario['max_step'] + 20 * (fate['rebounds'] + 1)
    assert sim.particles.n == 0


def test_zeno_guard_by_normal_speed_in_a_flow():
    """SRM gas, gravity onto the headwall, e = 0.5 there: the bounces die out and the
    particle sticks when the speed it would leave with falls below tolerance x U_w."""
    params = {**read_params_file(REPO / 'msg_configs' / 'srm_reference.yaml'),
              'walls.headwall.model': 'rebound', 'walls.headwall.restitution': 0.5}
    sim = Simulation(scenario(params))
    sim.add_particles([[0.02, 0.0, 0.001]], None, 800e-6, 150.0)
    events = events_of(sim, 5.0, every=0.1)
    fate = events[-1]
    assert (fate['type'], fate['outcome'], fate['guard']) == ('headwall', 'stick',
                                                             'normal_speed')
    assert 0 < fate['rebounds'] < 100
    threshold = sim.scenario['tolerance'] * sim.scenario.velocity_scale
    assert 0.5 * fate['normal_speed'] < threshold
    assert all(0.5 * e['normal_speed'] >= threshold for e in events if e['type'] == 'rebound')


def test_resimulation_of_a_bag_with_rebounds_is_exact(tmp_path):
    """`particle-sim run --mcap` with rebounding walls, then `replay --resimulate`."""
    (tmp_path / 'req.yaml').write_text(
        'count: 30\nposition: {r: 0.5, theta: 0.0, z: 0.001}\n'
        'spread: {r: 0.8, theta: 6.283, z: 0.0}\ndiameter: {min: 30.0e-6, max: 60.0e-6}\n')
    run = subprocess.run(
        [sys.executable, '-m', 'particle_sim.cli.main', 'run', '--params',
         str(REPO / 'msg_configs' / 'bv_thesis.yaml'), '--set', 'walls.side.model=rebound',
         '--set', 'walls.side.restitution=0.5', '--set', 'walls.headwall.model=rebound',
         '--set', 'walls.contact=surface', '--request', 'req.yaml', '--duration', '0.05',
         '--events', 'ev.jsonl', '--mcap', 'run.mcap'],
        cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
    assert (tmp_path / 'ev.jsonl').read_text().count('"rebound"') >= 10
    report = resimulate(tmp_path / 'run.mcap')
    assert report.ok and report.max_deviation == 0.0, report.mismatches[:3]


def test_a_particle_paused_by_a_full_rebound_record_goes_on_the_same(monkeypatch):
    """A kernel pass records at most BOUNCE_SLOTS rebounds of a particle, then the particle
    pauses and the next pass goes on from there: the same events, at the same times and
    places to round-off (the pause stores the chamber-frame state, as the end of every
    advance does, and the meridional form is taken up again from it)."""
    from particle_sim.engine import simulation

    def run(slots):
        monkeypatch.setattr(simulation, 'BOUNCE_SLOTS', slots)
        sim = rebounding(restitution=0.9)
        sim.add_particles([[0.02, -0.01, 0.2], [0.0, 0.05, 0.1]],
                          np.array([[7.0, 3.0, -0.4], [-2.0, 6.0, 1.0]]), 30e-6, 1000.0)
        return events_of(sim, 0.2, every=0.1), sim.particles.state[:, :sim.particles.n].copy()

    (one, state_one), (many, state_many) = run(1), run(64)
    assert sum(e['type'] == 'rebound' for e in one) >= 10
    assert [(e['id'], e['type'], e.get('boundary')) for e in one] == \
        [(e['id'], e['type'], e.get('boundary')) for e in many]
    for a, b in zip(one, many, strict=True):
        assert a['t'] == pytest.approx(b['t'], rel=1e-12)
        for key in ('x', 'y', 'z', 'vx', 'vy', 'vz'):
            assert a[key] == pytest.approx(b[key], rel=1e-9, abs=1e-12)
    np.testing.assert_allclose(state_one, state_many, rtol=1e-9, atol=1e-12)

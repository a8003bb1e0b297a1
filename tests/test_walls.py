"""Wall models, contact, the impact record and the hot-spot maps (engine.walls, engine.events,
engine.hot_spots; SPEC §3 Walls)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import REPO

from particle_sim.engine.events import EVENT_TYPES
from particle_sim.engine.hot_spots import HotSpotMap
from particle_sim.engine.request import parse_request
from particle_sim.engine.simulation import Simulation
from particle_sim.engine.walls import impact_record, rebound_velocity
from particle_sim.physics.parameters import ParameterError, check_value, scenario
from particle_sim.physics.params_file import read_params_file

GOLDEN = REPO / 'tests' / 'data' / 'fates_stick_centre.json'


def _run(case: dict, extra: dict) -> tuple[list[dict], Simulation]:
    params = {**read_params_file(REPO / case['params_file']), **case['set'], **extra}
    sim = Simulation(scenario(params))
    sim.inject(parse_request(json.dumps(case['request']), sim.request_defaults()))
    events = []
    for batch in sim.run(case['end'], case['every'], until_done=True):
        events += batch.to_dicts()
    return events, sim


@pytest.mark.parametrize('name', ['bv_reference', 'bv_thesis', 'srm_reference'])
def test_stick_and_centre_contact_keep_the_fates_of_before(name):
    """The defaults (stick, centre contact) give the fates recorded before the wall models
    existed (tests/data/fates_stick_centre.json, written by main at 13ff445: the Cartesian
    tracer, stick-only walls, tolerance 1e-8, max_step 1e-4, as the cases set): the same fate
    for every particle, at the same time, radius and height to the tracers' accuracy, whichever
    way the defaults are spelled. (Not the azimuth: after ~100 swirl turns the Cartesian
    tracer's exit azimuth was off by up to 2.6e-4 a, which the meridional tracer removed.)"""
    case = json.loads(GOLDEN.read_text())[name]
    spellings = ({}, {'walls.contact': 'centre', 'walls.side.model': 'stick',
                      'walls.headwall.model': 'stick', 'walls.side.restitution': 0.5},
                 {'wall_contact': 'center'})
    runs = [_run(case, extra) for extra in spellings]
    events, sim = runs[0]
    for other, _ in runs[1:]:  # bit for bit the same run
        assert other == events
    expected = case['events']
    assert [(e['id'], e['type']) for e in events] == [(e['id'], e['type']) for e in expected]
    a = sim.scenario.radius
    for got, want in zip(events, expected, strict=True):
        assert got['t'] == pytest.approx(want['t'], rel=1e-5)
        assert math.hypot(got['x'], got['y']) == pytest.approx(math.hypot(want['x'], want['y']),
                                                              abs=1e-6 * a)
        assert got['z'] == pytest.approx(want['z'], abs=1e-6 * a)
    assert sim.particles.n == case['live_at_end']
    for event in events:
        if event['type'] in ('wall_impact', 'headwall'):
            assert event['outcome'] == 'stick'
            assert event['boundary'] == {'wall_impact': 'side', 'headwall': 'headwall'}[
                event['type']]


def test_wall_parameters_are_validated_with_the_parameter_named():
    for name, value, reason in (('walls.side.model', 'bounce', 'not one of stick, rebound'),
                                ('walls.headwall.restitution', 1.5, 'above the maximum'),
                                ('walls.side.friction', -0.1, 'below the minimum'),
                                ('walls.contact', 'center', 'not one of centre, surface'),
                                ('walls.max_rebounds', 2.5, 'expected an integer')):
        with pytest.raises(ParameterError, match=reason) as info:
            check_value(name, value)
        assert info.value.name == name


@pytest.mark.parametrize('given, contact', [
    ({}, 'centre'), ({'wall_contact': 'surface'}, 'surface'),
    ({'walls.contact': 'surface'}, 'surface'), ({'wall_contact': 'center'}, 'centre'),
    ({'wall_contact': 'surface', 'walls.contact': 'surface'}, 'surface')])
def test_wall_contact_is_the_older_name_of_walls_contact(given, contact):
    """At start surface wins if either name says it; both names then agree."""
    p = scenario(given).params
    assert p['walls.contact'] == contact
    assert p['wall_contact'] == {'centre': 'center', 'surface': 'surface'}[contact]


def test_a_contact_change_at_run_time_wins_under_either_name():
    sim = Simulation(scenario({'wall_contact': 'surface'}))
    sim.update({'walls.contact': 'centre'})
    assert (sim.scenario['walls.contact'], sim.scenario['wall_contact']) == ('centre', 'center')
    sim.update({'wall_contact': 'surface'})
    assert (sim.scenario['walls.contact'], sim.scenario['wall_contact']) == ('surface', 'surface')
    with pytest.raises(ParameterError, match='contradicts'):
        sim.update({'wall_contact': 'center', 'walls.contact': 'surface'})
    assert sim.scenario['walls.contact'] == 'surface'  # a refused change changes nothing


def test_rebound_model_reverses_and_scales_the_normal_and_damps_the_tangential():
    n = np.array([0.6, 0.8, 0.0])
    v = np.array([3.0, -1.0, 2.0])
    vn = v @ n
    vt = v - vn * n
    for e, mu in ((1.0, 0.0), (0.5, 0.0), (0.3, 0.25)):
        out = np.array(rebound_velocity(*v, *n, e, mu))
        assert out @ n == pytest.approx(-e * vn, rel=1e-15)
        np.testing.assert_allclose(out - (out @ n) * n, (1.0 - mu) * vt, rtol=1e-14)
    mirror = np.array(rebound_velocity(*v, *n, 1.0, 0.0))
    assert np.linalg.norm(mirror) == pytest.approx(np.linalg.norm(v), rel=1e-15)


def test_impact_record_against_closed_form():
    """A 30 um particle of 1000 kg/m^3 meeting the side wall at 30 degrees from the normal
    at 4 m/s, and the headwall head-on at 2 m/s."""
    d, rho = 30e-6, 1000.0
    theta = 0.7
    er = np.array([math.cos(theta), math.sin(theta), 0.0])
    et = np.array([-math.sin(theta), math.cos(theta), 0.0])
    v_side = 4.0 * (math.cos(math.pi / 6) * er + math.sin(math.pi / 6) * et)
    rec = impact_record(np.array([0.1 * er, [0.02, 0.0, 0.0]]),
                        np.array([v_side, [0.0, 0.0, -2.0]]), np.full(2, d), np.full(2, rho),
                        np.array([False, True]))
    mass = rho * math.pi * d**3 / 6
    np.testing.assert_allclose(rec['mass'], mass)
    np.testing.assert_allclose(rec['normal_speed'], [4.0 * math.cos(math.pi / 6), 2.0])
    np.testing.assert_allclose(rec['tangential_speed'], [2.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(rec['impact_angle'], [math.pi / 6, 0.0], atol=1e-15)
    np.testing.assert_allclose(rec['kinetic_energy'], [0.5 * mass * 16.0, 0.5 * mass * 4.0])


def _bv_thesis(**extra) -> Simulation:
    params = {**read_params_file(REPO / 'msg_configs' / 'bv_thesis.yaml'), **extra}
    return Simulation(scenario(params), seed=3)


def _spread(sim: Simulation, count: int) -> None:
    sim.inject(parse_request(json.dumps({
        'count': count, 'position': {'r': 0.5, 'theta': 0.0, 'z': 0.001},
        'spread': {'r': 0.8, 'theta': 6.283, 'z': 0.0},
        'diameter': {'min': 40e-6, 'max': 60e-6}}), sim.request_defaults()))


def _run_all(sim: Simulation, end: float = 0.2) -> list:
    return list(sim.run(end, 0.01, until_done=True))


def test_hot_spot_maps_hold_every_deposited_kilogram_and_joule():
    """Every stick's mass and every contact's kinetic energy lands in exactly one bin of the
    maps, binned where the event happened; the bins tile the side wall and the headwall."""
    sim = _bv_thesis()
    _spread(sim, 30)
    batches = _run_all(sim)
    events = [e for b in batches for e in b.to_dicts()]
    sticks = [e for e in events if e.get('outcome') == 'stick']
    assert len(sticks) >= 20
    hs = sim.hot_spots
    assert hs.total('mass') == pytest.approx(sum(e['mass'] for e in sticks), rel=1e-12)
    assert hs.total('energy') == pytest.approx(sum(e['kinetic_energy'] for e in sticks),
                                               rel=1e-12)
    assert hs.total('impacts') == len(sticks)
    sc = sim.scenario
    r_wall = sc['wall_radius_ratio'] * sc.radius
    assert hs.side.area.sum() == pytest.approx(2 * math.pi * r_wall * sc.length, rel=1e-12)
    assert hs.headwall.area.sum() == pytest.approx(math.pi * r_wall**2, rel=1e-12)
    side = [e for e in sticks if e['boundary'] == 'side']
    i = np.searchsorted(hs.side.edges, [e['z'] for e in side], side='right') - 1
    j = np.searchsorted(hs.side.theta_edges, [math.atan2(e['y'], e['x']) for e in side],
                        side='right') - 1
    expected = np.zeros(hs.side.area.shape)
    np.add.at(expected, (i, j), [e['mass'] for e in side])
    np.testing.assert_allclose(hs.side.sums['mass'], expected, rtol=1e-12)
    points, values = hs.surface_cells('mass')
    assert len(points) == np.count_nonzero(hs.side.sums['mass']) + np.count_nonzero(
        hs.headwall.sums['mass'])
    assert np.all(values > 0.0)


def test_escape_removes_the_particle_and_deposits_nothing():
    """Escape at the side wall: the same fates and events as stick, outcome escape, and empty
    maps (the boundary is open)."""
    stick, escape = _bv_thesis(), _bv_thesis(**{'walls.side.model': 'escape'})
    runs = []
    for sim in (stick, escape):
        _spread(sim, 12)
        runs.append([e for b in _run_all(sim) for e in b.to_dicts()])
    assert [e['type'] for e in runs[0]] == [e['type'] for e in runs[1]]
    walls = [e for e in runs[1] if e['type'] == 'wall_impact']
    assert walls and all(e['outcome'] == 'escape' for e in walls)
    assert escape.hot_spots.total('mass') == 0.0
    assert escape.hot_spots.total('impacts') == 0.0
    assert stick.hot_spots.total('impacts') == len(walls)
    for a, b in zip(runs[0], runs[1], strict=True):
        assert {k: v for k, v in a.items() if k != 'outcome'} == \
            {k: v for k, v in b.items() if k != 'outcome'}


def test_every_event_type_is_named():
    assert set(EVENT_TYPES.values()) == {'wall_impact', 'headwall', 'rebound', 'exit',
                                         'invalid'}


def test_hot_spot_map_bins_and_areas():
    hs = HotSpotMap(0.1, 0.5, 5, 4, 8)
    assert hs.side.area.shape == (5, 8) and hs.headwall.area.shape == (4, 8)
    np.testing.assert_allclose(hs.side.area, 0.1 * 0.1 * (2 * math.pi / 8))
    np.testing.assert_allclose(hs.headwall.area[:, 0],
                               0.5 * (2 * math.pi / 8) * np.diff(np.linspace(0, 0.1, 5)**2))

"""Where the wall contacts go: the hot-spot markers, the Rerun map, the sweeps' Parquet columns
and `study hot-spots` (SPEC §3 Walls, §6)."""

from __future__ import annotations

import csv
import json
import subprocess

import numpy as np
import pyarrow.parquet as pq
import pytest
from conftest import REPO, VENV_BIN
from rclpy.serialization import deserialize_message
from visualization_msgs.msg import MarkerArray

from particle_sim.engine.hot_spots import MAP_COLUMNS
from particle_sim.engine.request import parse_request
from particle_sim.engine.simulation import Simulation
from particle_sim.physics.parameters import scenario
from particle_sim.physics.params_file import read_params_file
from particle_sim.recording.rerun_recorder import RerunRecorder
from particle_sim.ros import messages
from particle_sim.studies.hot_spots import hot_spots
from particle_sim.sweeps.outputs import fates_schema, write_fates

pytestmark = pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning")


@pytest.fixture(scope='module')
def rebounding_run():
    """BV thesis case, rebounding side wall (e = 0.5), 20 heavy particles for 0.05 s."""
    params = {**read_params_file(REPO / 'msg_configs' / 'bv_thesis.yaml'),
              'walls.side.model': 'rebound', 'walls.side.restitution': 0.5}
    sim = Simulation(scenario(params), seed=2)
    sim.inject(parse_request(json.dumps({
        'count': 20, 'position': {'r': 0.5, 'theta': 0.0, 'z': 0.001},
        'spread': {'r': 0.8, 'theta': 6.283, 'z': 0.0},
        'diameter': {'min': 40e-6, 'max': 60e-6}}), sim.request_defaults()))
    batches = list(sim.run(0.05, 0.01))
    return sim, [e for b in batches for e in b.to_dicts()]


def test_rebounds_and_sticks_fill_the_map(rebounding_run):
    sim, events = rebounding_run
    rebounds = [e for e in events if e['type'] == 'rebound']
    sticks = [e for e in events if e.get('outcome') == 'stick']
    assert rebounds and sticks
    hs = sim.hot_spots
    assert hs.total('impacts') == len(rebounds) + len(sticks)
    assert hs.total('mass') == pytest.approx(sum(e['mass'] for e in sticks), rel=1e-12)
    assert hs.total('energy') == pytest.approx(
        sum(e['kinetic_energy'] for e in rebounds + sticks), rel=1e-12)


def test_hot_spot_markers_decode_as_a_cube_list_on_the_wall(rebounding_run):
    sim, _ = rebounding_run
    points, energy = sim.hot_spots.surface_cells('energy')
    spec = messages.hot_spot_cubes(points, energy, sim.scenario.radius)
    msg = deserialize_message(messages.marker_array([spec], 123, 'chamber'), MarkerArray)
    (marker,) = msg.markers
    assert (marker.ns, marker.type, len(marker.points), len(marker.colors)) == (
        'hot_spots', messages.CUBE_LIST, len(points), len(points))
    r = np.hypot([p.x for p in marker.points], [p.y for p in marker.points])
    z = np.array([p.z for p in marker.points])
    r_wall = sim.scenario['wall_radius_ratio'] * sim.scenario.radius
    assert np.all(np.isclose(r, r_wall) | (z == 0.0))
    brightest = int(np.argmax(energy))
    assert marker.colors[brightest].r == pytest.approx(max(c.r for c in marker.colors))
    empty = messages.hot_spot_cubes(np.zeros((0, 3)), np.zeros(0), 0.1)
    assert len(deserialize_message(messages.marker_array([empty], 0, 'chamber'),
                                   MarkerArray).markers[0].points) == 0


def test_hot_spots_in_a_rerun_recording_verify(rebounding_run, tmp_path):
    sim, _ = rebounding_run
    path = tmp_path / 'hot.rrd'
    with RerunRecorder(path, chamber_radius=0.1, chamber_length=0.5, kind='bv') as rec:
        rec.log_hot_spots(0.01, *sim.hot_spots.surface_cells('energy'))
        rec.log_hot_spots(0.02, np.zeros((0, 3)), np.zeros(0))  # nothing yet: nothing logged
    out = subprocess.run([str(VENV_BIN / 'rerun'), 'rrd', 'verify', str(path)],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr


def test_sweep_fates_carry_the_contact_columns(rebounding_run, tmp_path):
    _, events = rebounding_run
    fates = [e for e in events if e['type'] != 'rebound']
    schema = fates_schema({})
    path = tmp_path / 'part.parquet'
    write_fates(path, fates, 0, {}, schema, {'injected': 20})
    table = pq.read_table(path).to_pylist()
    assert len(table) == len(fates)
    for row, event in zip(table, fates, strict=True):
        for name in ('boundary', 'outcome', 'rebounds', 'normal_speed', 'tangential_speed',
                     'impact_angle', 'kinetic_energy', 'mass'):
            assert row[name] == event.get(name)  # null for exits


def test_study_hot_spots_writes_the_maps(tmp_path):
    summary = hot_spots(tmp_path)
    assert (tmp_path / 'hot-spots.png').stat().st_size > 0
    with (tmp_path / 'hot-spots.csv').open() as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ['case', *MAP_COLUMNS]
    for case, s in summary.items():
        mine = [r for r in rows if r['case'] == case]
        assert sum(int(r['impacts']) for r in mine) == s['impacts'] > 0
        assert sum(float(r['mass']) for r in mine) == pytest.approx(s['deposited_mass_kg'],
                                                                    rel=1e-5)


def test_wall_parameters_change_at_run_time_the_map_bins_do_not():
    from rclpy.parameter import Parameter

    from particle_sim.physics.parameters import ParameterError, defaults
    from particle_sim.ros.parameters import RESTART_REASON, check_changes

    current = scenario(defaults()).params
    changes = check_changes([Parameter('walls.side.model', value='rebound'),
                             Parameter('walls.headwall.restitution', value=0.3),
                             Parameter('walls.contact', value='surface')], current)
    assert changes == {'walls.side.model': 'rebound', 'walls.headwall.restitution': 0.3,
                       'walls.contact': 'surface'}
    with pytest.raises(ParameterError, match=RESTART_REASON):
        check_changes([Parameter('hot_spots.axial_bins', value=10)], current)
    with pytest.raises(ParameterError, match='walls.side.model'):
        check_changes([Parameter('walls.side.model', value='bounce')], current)

"""`particle-sim run`, as a user runs it: a subprocess of the installed console script."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
BV = REPO / 'msg_configs' / 'bv_reference.yaml'
REQUEST = """count: 40
position: {r: 0.5, theta: 0.0, z: 0.001}
spread: {r: 0.8, theta: 6.283, z: 0.0}
diameter: {min: 1.0e-6, max: 50.0e-6, distribution: log-uniform}
label: cli-test
"""


def particle_sim(*args, cwd):
    return subprocess.run([sys.executable, '-m', 'particle_sim.cli.main', *map(str, args)],
                          cwd=cwd, capture_output=True, text=True, timeout=300)


@pytest.fixture
def request_file(tmp_path):
    path = tmp_path / 'req.yaml'
    path.write_text(REQUEST)
    return path


def test_until_done_gives_one_event_per_particle(tmp_path, request_file):
    out = particle_sim('run', '--params', BV, '--request', request_file, '--until-done',
                       '--events', 'out.jsonl', '--trajectories', 'traj.csv', '--every', '0.005',
                       cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    events = [json.loads(line) for line in (tmp_path / 'out.jsonl').read_text().splitlines()]
    assert sorted(e['id'] for e in events) == list(range(40))
    for e in events:
        assert e['type'] in {'wall_impact', 'headwall', 'exit'}
        assert e['label'] == 'cli-test'
        assert {'t', 'x', 'y', 'z', 'r_over_a', 'z_over_a', 'diameter'} <= e.keys()
        assert 1e-6 <= e['diameter'] <= 50e-6
        if e['type'] == 'exit':
            assert e['z_over_a'] == pytest.approx(5.0) and e['z'] == pytest.approx(0.5)
    with open(tmp_path / 'traj.csv') as f:
        rows = list(csv.reader(f))
    assert rows[0] == ['t', 'id', 'x', 'y', 'z', 'vx', 'vy', 'vz', 'diameter']
    times = sorted({float(r[0]) for r in rows[1:]})
    assert times[0] == 0.0 and times[1] == pytest.approx(0.005)
    assert len([r for r in rows[1:] if float(r[0]) == 0.0]) == 40
    assert '40 injected' in out.stdout


def test_set_override_and_duration(tmp_path, request_file):
    out = particle_sim('run', '--params', BV, '--set', 'gas.density=0.3', '--set',
                       'forces.saffman=false', '--request', request_file, '--duration', '0.01',
                       '--events', 'ev.jsonl', cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert 'still live' in out.stdout


@pytest.mark.parametrize(('args', 'message'), [
    (['--set', 'gas.density=-1'], 'gas.density'),
    (['--set', 'no_such.parameter=1'], 'no_such.parameter: unknown parameter'),
    (['--set', 'chamber=cone'], 'chamber'),
])
def test_bad_parameters_are_refused_by_name(tmp_path, request_file, args, message):
    out = particle_sim('run', '--params', BV, *args, '--request', request_file,
                       '--duration', '0.001', cwd=tmp_path)
    assert out.returncode == 2
    assert message in out.stderr


def test_bad_request_is_refused_by_field(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('count: 5\ndiameter: -1.0e-6\n')
    out = particle_sim('run', '--params', BV, '--request', bad, '--duration', '0.001',
                       '--events', 'ev.jsonl', cwd=tmp_path)
    assert out.returncode == 2
    assert 'diameter' in out.stderr
    assert not (tmp_path / 'ev.jsonl').exists()  # nothing written for a refused run


def test_recorded_clouds_hold_the_live_particles(tmp_path, request_file):
    from particle_sim.recording.mcap_reader import decode, iter_messages

    out = particle_sim('run', '--params', BV, '--request', request_file, '--until-done',
                       '--every', '0.01', '--mcap', 'run.mcap', cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    widths = [decode(m.type_name, m.data).width for m in iter_messages(tmp_path / 'run.mcap')
              if m.topic == '/particle_sim/particles']
    assert widths[0] == 40 and widths[-1] == 0
    assert widths == sorted(widths, reverse=True)


def test_bag_shorthand_is_the_record_parameter(tmp_path, request_file):
    """`--bag DIR` is `--set record.bag=DIR`: the same directory, the same messages; with
    record.mcap set too, either way, the run is refused naming record.bag."""
    from rosbags.highlevel import AnyReader

    def messages(bag: Path) -> list[tuple[str, int, bytes]]:
        with AnyReader([bag]) as reader:
            return [(c.topic, t, raw) for c, t, raw in reader.messages()]

    common = ('run', '--params', BV, '--request', request_file, '--duration', '0.005',
              '--every', '0.0005', '--set', 'record.max_bag_size=4000')
    flag = particle_sim(*common, '--bag', 'by_flag', cwd=tmp_path)
    param = particle_sim(*common, '--set', 'record.bag=by_param', cwd=tmp_path)
    assert flag.returncode == 0 == param.returncode, flag.stderr + param.stderr
    assert 'bag: by_flag' in flag.stdout and 'bag: by_param' in param.stdout
    files = {name: sorted(p.name.replace(name, 'X') for p in (tmp_path / name).iterdir())
             for name in ('by_flag', 'by_param')}
    assert files['by_flag'] == files['by_param'] and len(files['by_flag']) > 2  # split
    by_flag, by_param = messages(tmp_path / 'by_flag'), messages(tmp_path / 'by_param')
    assert by_flag == by_param and {'/particle_sim/particles', '/particle_sim/events',
                                    '/particle_sim/inject', '/clock'} == {m[0] for m in by_flag}
    for both in (('--bag', 'b2', '--mcap', 'r.mcap'), ('--bag', 'b3', '--set', 'record.mcap=m')):
        refused = particle_sim(*common, *both, cwd=tmp_path)
        assert refused.returncode == 2 and 'record.bag: record.mcap is set too' in refused.stderr


def test_thesis_scenario_reproduces_fig_5_4_from_r_0_1(tmp_path):
    """msg_configs/bv_thesis.yaml (SRM gas, drag only, wall at r/a = 0.99): from r/a = 0.1 the
    1 and 25 um particles stay in the inner vortex and exit, the 50 um one hits the wall next to
    the headwall (thesis Figs. 5-4, 5-5)."""
    out = particle_sim('run', '--params', REPO / 'msg_configs' / 'bv_thesis.yaml', '--request',
                       REPO / 'msg_configs' / 'demo_requests' / 'fig5-4_r0.1.yaml',
                       '--until-done', '--events', 'ev.jsonl', cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    fate = {round(e['diameter'] * 1e6): e for e in map(
        json.loads, (tmp_path / 'ev.jsonl').read_text().splitlines())}
    assert fate[1]['type'] == 'exit' and fate[25]['type'] == 'exit'
    assert fate[1]['r_over_a'] < 0.1 < fate[25]['r_over_a'] < 1 / 2**0.5
    assert fate[50]['type'] == 'wall_impact' and fate[50]['z_over_a'] < 0.01


def test_tolerance_sets_the_accuracy_and_the_steps(tmp_path):
    """`--set tolerance=1e-9` lands exit and impact points within 1e-5 a of scipy Radau (an
    independent solver on the exact flow); `--set tolerance=1e-5` takes several times fewer
    steps, read from the fate events; the summary reports the steps."""
    from particle_sim.engine.reference import reference_trajectory
    from particle_sim.engine.simulation import Simulation
    from particle_sim.physics.parameters import scenario
    from particle_sim.physics.params_file import read_params_file

    thesis = REPO / 'msg_configs' / 'bv_thesis.yaml'
    request = tmp_path / 'req.yaml'
    request.write_text('{count: 3, position: {r: 0.1, z: 0.001}, '
                       'diameter: [5.0e-6, 25.0e-6, 50.0e-6]}')
    fates = {}
    for tol in ('1e-9', '1e-5'):
        out = particle_sim('run', '--params', thesis, '--set', f'tolerance={tol}', '--request',
                           request, '--until-done', '--events', f'{tol}.jsonl', cwd=tmp_path)
        assert out.returncode == 0, out.stderr
        assert 'tracer steps:' in out.stdout and f'(tolerance {float(tol):g})' in out.stdout
        events = [json.loads(x) for x in (tmp_path / f'{tol}.jsonl').read_text().splitlines()]
        fates[tol] = {e['id']: e for e in events}
    sim = Simulation(scenario(read_params_file(thesis)))
    a = sim.scenario.radius
    for i, e in fates['1e-9'].items():
        x0 = np.array([0.1 * a, 0.0, 0.001 * a])
        ref = reference_trajectory(sim, x0, sim.gas_velocity(x0[None])[0], e['diameter'],
                                   e['density'], 1.0, rtol=1e-10)
        assert e['type'] == ref.fate
        assert np.linalg.norm(ref.state_fate[:3] - [e[c] for c in 'xyz']) < 1e-5 * a
        assert e['steps'] > 3 * fates['1e-5'][i]['steps'] > 0

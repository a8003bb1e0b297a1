"""Parameter files and `--set` overrides (physics.params_file)."""

import pytest

from particle_sim.physics.parameters import ParameterError, scenario
from particle_sim.physics.params_file import parse_set, read_params_file, scenario_file


def test_reference_files_hold_the_thesis_tables():
    bv = scenario(read_params_file(scenario_file('bv_reference.yaml')))
    assert (bv.kind, bv.radius, bv.length_ratio, bv['bv.kappa'], bv['bv.vortex_reynolds'],
            bv['bv.inlet_velocity']) == ('bv', 0.1, 5.0, 0.05, 250.0, 50.0)  # Table 3-2
    assert bv.reynolds == pytest.approx(250.0 / (2 * 3.141592653589793 * 0.05))
    srm = scenario(read_params_file(scenario_file('srm_reference.yaml')))
    assert (srm.kind, srm.length_ratio, srm['srm.epsilon'], srm['particle.density_ratio']) == \
        ('srm', 20.0, 0.001, 500.0)  # Table 3-1
    assert srm.gas_density == pytest.approx(0.3)  # mu / (eps a U_w)


def test_missing_scenario_file_is_named():
    with pytest.raises(ParameterError, match='no_such.yaml'):
        scenario_file('no_such.yaml')


def test_set_parses_yaml_values_and_the_exponent_quirk():
    assert parse_set('gas.density=0.3') == ('gas.density', 0.3)
    assert parse_set('max_step=1e-5') == ('max_step', 1e-5)  # PyYAML reads 1e-5 as a string
    assert parse_set('forces.saffman=false') == ('forces.saffman', False)
    assert parse_set('gravity=[0, -9.81, 0]') == ('gravity', [0.0, -9.81, 0.0])
    for bad, name in (('gas.density', '--set'), ('nope=1', 'nope'), ('seed=1.5', 'seed')):
        with pytest.raises(ParameterError) as err:
            parse_set(bad)
        assert err.value.name == name


def test_params_file_errors_name_the_file(tmp_path):
    path = tmp_path / 'bad.yaml'
    path.write_text('other_node:\n  ros__parameters: {seed: 1}\n')
    with pytest.raises(ParameterError, match='particle_sim'):
        read_params_file(path)
    path.write_text('particle_sim:\n  ros__parameters: {gas: {density: -1.0}}\n')
    with pytest.raises(ParameterError) as err:
        read_params_file(path)
    assert err.value.name == 'gas.density'


def test_params_file_reads_exponent_literals_as_numbers(tmp_path):
    path = tmp_path / 'p.yaml'
    path.write_text('particle_sim:\n  ros__parameters:\n    max_step: 1e-5\n'
                    '    particle: {diameter: 25e-6}\n')
    assert read_params_file(path) == {'max_step': 1e-5, 'particle.diameter': 25e-6}

"""The confinement fraction is one figure under one definition wherever it is shown (SPEC §3):
exits among the particles whose fate is known (exit, wall_impact, headwall)."""

from __future__ import annotations

import contextlib
import csv
import io
import math
import re
from pathlib import Path

import pyarrow as pa
import pytest
import rerun.chunk
from conftest import REPO
from ros_client import connected_client, start_node, stop_node
from sweep_helpers import cli, write

from particle_sim.engine.confinement import confinement_fraction, describe

# The BV reference case (the SRM gas) and thesis Fig. 5-4's particles from r/a = 0.5: 1 and
# 25 um exit, 50 um is flung into the wall layer and carried to the headwall. The old run and
# Rerun figure (1 - wall impacts / injected) was 1.0 here; the definition gives 2/3.
PARAMS = REPO / 'msg_configs' / 'bv_reference.yaml'
REQUEST = REPO / 'msg_configs' / 'demo_requests' / 'fig5-4_r0.5.yaml'
EXPECTED = 2 / 3
SWEEP = f"""params: {PARAMS}
grid:
  request.position.r: [0.5]
request: {{count: 3, position: {{r: 0.5, theta: 0.0, z: 0.001}},
          diameter: [1.0e-6, 25.0e-6, 50.0e-6], velocity: fluid, label: fig5-4 r/a=0.5}}
until_done: true
max_duration: 1.0
seed: 0
"""


def test_the_definition() -> None:
    assert confinement_fraction({'exit': 6, 'wall_impact': 1, 'headwall': 3, 'invalid': 5,
                                 'injected': 20}) == 0.6
    assert math.isnan(confinement_fraction({'injected': 4, 'invalid': 1}))
    assert describe({'exit': 1, 'headwall': 1}).startswith('confinement 0.500 (exits among the 2')
    assert describe({}).startswith('confinement n/a')


def _printed(text: str) -> float:
    return float(re.search(r'confinement (\d\.\d+) \(exits among', text).group(1))


def _rerun_series(path: Path) -> float:
    """The last value of /stats/confinement on the sim_time timeline of a .rrd."""
    rows = []
    for chunk in rerun.chunk.RrdReader(path).stream():
        if chunk.entity_path == '/stats/confinement' and not chunk.is_static:
            batch = chunk.to_record_batch()  # (the static chunk holds the series' style)
            names = batch.schema.names
            times = batch.column(names.index('sim_time')).cast(pa.int64()).to_pylist()
            values = batch.column(next(n for n in names if 'scalars' in n.lower())).to_pylist()
            rows += [(t, v[0]) for t, v in zip(times, values, strict=True)]
    return max(rows)[1]


@pytest.mark.slow
@pytest.mark.ros
@pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning")
def test_one_figure_from_demo_run_rerun_diagnostics_and_sweep(colcon_install, ros_env,
                                                              tmp_path: Path) -> None:
    from particle_sim.cli.demo_cmd import _summary, _Watcher

    rrd = tmp_path / 'run.rrd'
    run = cli('run', '--params', PARAMS, '--request', REQUEST, '--until-done', '--rrd', rrd,
              env=ros_env)
    assert run.returncode == 0, run.stdout + run.stderr
    assert '2 exits' in run.stdout and '1 headwall' in run.stdout, run.stdout
    figures = {'run summary': _printed(run.stdout), 'Rerun series': _rerun_series(rrd)}

    out = tmp_path / 'sweep'
    sweep = cli('sweep', write(tmp_path / 'one.yaml', SWEEP), '--out', out, '--workers', '1',
                env=ros_env, timeout=600)
    assert sweep.returncode == 0, sweep.stdout + sweep.stderr
    with open(out / 'summary.csv') as fh:
        (row,) = list(csv.DictReader(fh))
    figures['summary.csv'] = float(row['confinement'])

    proc = start_node(colcon_install, ros_env, 'real_time_factor:=0.1')
    try:
        with connected_client() as c:
            watcher = _Watcher(c.node)  # the demo's own event collector and summary
            c.send(REQUEST.read_text())
            assert c.spin_until(lambda: watcher.done == 3, 120.0), watcher.outcomes
            assert c.spin_until(lambda: c.diagnostics.get('headwall') == '1'
                                and c.diagnostics.get('exits') == '2', 10.0), c.diagnostics
            figures['/diagnostics'] = float(c.diagnostics['confinement'])
            printed = io.StringIO()
            with contextlib.redirect_stdout(printed):
                _summary(watcher, PARAMS, None)
            figures['demo summary'] = _printed(printed.getvalue())
    finally:
        out = stop_node(proc)
    assert proc.returncode == 0, out
    assert figures == pytest.approx(dict.fromkeys(figures, EXPECTED), abs=5e-4), figures

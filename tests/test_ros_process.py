"""The node's process life: recording to MCAP/Rerun and a clean SIGTERM; `particle-sim demo`."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest
from conftest import REPO, domain_id_for, install_env

from particle_sim.recording.mcap_reader import is_complete, iter_messages
from particle_sim.recording.resimulate import resimulate

pytestmark = pytest.mark.ros


def test_sigterm_closes_the_recordings(colcon_install, ros_env, tmp_path):
    """A node recording with no subscriber at all: SIGTERM ends it with status 0 and complete
    files holding the published topics (cloud, clock, markers latched and not)."""
    exe = colcon_install / 'particle_sim' / 'lib' / 'particle_sim' / 'particle_sim_node'
    mcap, rrd = tmp_path / 'run.mcap', tmp_path / 'run.rrd'
    env = dict(install_env(colcon_install, ros_env),
               ROS_DOMAIN_ID=str(domain_id_for(__name__, offset=50)))
    proc = subprocess.Popen(
        [str(exe), '--ros-args', '--params-file', str(REPO / 'msg_configs/srm_reference.yaml'),
         '-p', f'record.mcap:={mcap}', '-p', f'record.rrd:={rrd}'],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 30
    while not (mcap.exists() and mcap.stat().st_size > 0) and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(1.5)
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0, out
    assert 'Traceback' not in out
    assert is_complete(mcap) and rrd.stat().st_size > 0
    topics = {topic for topic, *_ in iter_messages(mcap)}
    assert {'/particle_sim/particles', '/clock', '/particle_sim/markers',
            '/diagnostics'} <= topics


def test_demo_runs_the_fig_5_4_case(ros_env, tmp_path):
    """`make run`'s job, shortened to 0.1 s of simulated time: on the thesis's scenario the 1 um
    Fig. 5-4 particles exit and the 50 um ones reach the wall, from every start."""
    env = dict(ros_env)
    env.pop('ROS_DOMAIN_ID')  # the demo picks its own
    done = subprocess.run(
        [sys.executable, '-m', 'particle_sim.cli.main', 'demo', '--real-time-factor', '0.25',
         '--max-sim-time', '0.1', '--out', str(tmp_path)], env=env, capture_output=True,
        text=True, timeout=600, cwd=REPO)
    assert done.returncode == 0, done.stdout + done.stderr
    out = done.stdout
    assert 'msg_configs/bv_thesis.yaml' in out
    # the four demo requests and one wave of the size spread (at 0.05 s)
    assert 'injected 409' in out and 'confinement 0.' in out
    rows = [line.split() for line in out.splitlines() if 'fig5-4 r/a=' in line]
    fates = {(row[1], row[2]): row[3] for row in rows}
    for start in ('r/a=0.1', 'r/a=0.5', 'r/a=0.9'):
        assert fates[(start, '1.0')] == 'exit' and fates[(start, '50.0')] == 'wall_impact'
    assert out.count('(as the thesis:') == 2 and 'NOT as' not in out
    (run_dir,) = tmp_path.iterdir()
    assert is_complete(run_dir / 'run.mcap') and f'rerun {run_dir / "run.rrd"}' in out
    topics = [topic for topic, *_ in iter_messages(run_dir / 'run.mcap')]
    assert topics.count('/particle_sim/inject') == 5  # every request, as received
    # the demo's requests are applied over more than one tick (the request budget): the bag
    # still re-runs exactly, from the `injected` events
    report = resimulate(run_dir / 'run.mcap')
    assert report.ok and report.requests == 5 and report.max_deviation == 0.0, \
        report.mismatches[:3]

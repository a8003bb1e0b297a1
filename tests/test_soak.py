"""The soak (bench/soak.py) in small: half a minute of the node at 30 Hz with churn, recording a
split bag; every request accounted for, every recorded message read back by rosbags."""

import csv
import json
import subprocess
import sys

import pytest
from conftest import REPO, domain_id_for

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def test_short_soak_loses_nothing(ros_env, tmp_path):
    out = tmp_path / 'soak'
    cmd = [sys.executable, str(REPO / 'bench' / 'soak.py'), '--minutes', '0.5', '--out', str(out),
           '--domain', str(domain_id_for(__name__, offset=1)), '--target-live', '2000',
           '--feed', '100', '--every', '6', '--log-every', '5', '--bad-every', '10',
           '--max-bag-size', '3000000', '--max-bag-duration', '10.0']
    done = subprocess.run(cmd, env=ros_env, capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    summary = json.loads((out / 'soak.json').read_text())
    assert summary['ok'] and all(summary['checks'].values()), summary['checks']
    assert summary['node_exit_status'] == 0
    assert summary['requests_sent'] >= 28 and summary['bad_requests_sent'] >= 2
    assert summary['interventions'] >= 4  # pauses and parameter changes
    events = summary['events_received']
    assert events['exit'] > 0 and events['wall_impact'] > 0 and events['pause'] >= 4
    assert summary['bag']['splits'] >= 2 and summary['bag']['read'] > 1000
    with open(out / 'soak.csv') as f:
        rows = list(csv.DictReader(f))
    assert len(rows) >= 6 and all(float(r['rss_mb']) > 0 for r in rows)
    assert (out / 'soak.png').stat().st_size > 10_000

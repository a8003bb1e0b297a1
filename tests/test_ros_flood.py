"""A flood of hostile and valid requests at >= 1000 per second while particles are live: the node
stays up, keeps its tick period, bounds its memory, and accounts for every request.

The flood comes from another process (`ros_client.flood_main`) cycling through a corpus of
malformed requests on all three inputs, valid ones, and "heavy" ones (20 000 particles over the
live cap: each costs ~1 ms to sample before the cap refuses it). Half the messages are heavy, so
the node's request budget (a quarter of each 33 ms tick) cannot keep up: the queue fills and the
node must shed requests, not ticks.

Tick period bound: p99 of the tick-to-tick interval under 2x the period. A tick that overruns
makes rcl skip the missed period, so an interval of 2 periods or more is a lost tick; p99 under
2x means fewer than 1 % of the ticks were lost during the flood.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil
import pytest
import rclpy
from conftest import install_env
from ros_client import Client, connected_client, start_node, stop_node

from particle_sim.recording.mcap_reader import is_complete, iter_messages

pytestmark = [pytest.mark.ros, pytest.mark.slow,
              pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning")]

DOMAIN_RANGE = (141, 180)
RTF = 0.0005  # particles live through the flood (the inner vortex carries them out slowly)
RATE = 1200.0  # messages per second asked of the flood process
SECONDS = 3.0
PERIOD_MS = 1e3 / 30.0
RSS_GROWTH_MB = 40.0  # queue <= 1000 parsed requests, ring buffers of fixed size: no growth
MAX_PARTICLES = 3000

HEAVY = '{count: 20000, position: {r: 0.5, z: 2.0}, spread: {r: 0.4, theta: 6.283}, label: heavy}'
VALID = '{count: 1, position: {r: 0.5, z: 2.5}, diameter: 1.0e-6, label: valid}'
MALFORMED = [
    '{count: [',  # syntax
    '{"count": 5,',  # JSON syntax
    'colour: red',  # unknown key
    'diameter: -1.0e-6',  # negative size
    'diameter: .nan',
    '{"diameter": NaN}',
    '{"count": 1e400}',  # inf through JSON
    'position: {r: 1.5}',  # outside the chamber
    'position: {x: 0.2, y: 0.0, z: 0.1}',
    'count: 100000000',  # over the per-request cap
    'count: 3.5',
    'velocity: [1.0, .inf, 0.0]',
    'a: &x [1]\nb: *x',  # alias
    '[' * 40 + ']' * 40,  # depth
    '',
    'label: ' + 'x' * 300,
    '\x00\xff',
]
CORPUS = ([['inject', HEAVY], ['inject', VALID]] * 4
          + [x for text in MALFORMED for x in (['inject', text], ['inject', HEAVY])]
          + [x for case in ('short data', 'point_step', 'row_step', 'no z', 'outside', 'nan',
                            'negative diameter', 'map frame', 'valid')
             for x in (['inject_cloud', case], ['inject', HEAVY])]
          + [x for case in ('map frame', 'outside', 'nan', 'valid')
             for x in (['clicked_point', case], ['inject', HEAVY])])


@pytest.fixture(scope='module')
def bag(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp('flood') / 'flood.mcap'


@pytest.fixture(scope='module')
def node(colcon_install, ros_env, bag):
    proc = start_node(colcon_install, ros_env, f'real_time_factor:={RTF}',
                      'forces.gravity:=false', f'max_particles:={MAX_PARTICLES}',
                      f'record.mcap:={bag}')
    yield proc
    if proc.poll() is None:
        stop_node(proc)


@pytest.fixture(scope='module')
def client(node):
    with connected_client() as c:
        yield c


def _diag(c: Client, key: str) -> int:
    return int(c.diagnostics.get(key, -1))


def test_flood(node, client, colcon_install, ros_env, tmp_path, bag):
    c = client
    c.send('{count: 1000, position: {r: 0.35, z: 0.6}, spread: {r: 0.5, theta: 6.283, z: 0.8}, '
           'diameter: 1.0e-6, label: live}')
    assert c.spin_until(lambda: c.labelled('live', {'injected'}), 15.0)
    # the first tick with particles compiles the engine's kernels (numba, ~10 s)
    t0 = time.monotonic()
    assert c.spin_until(lambda: _diag(c, 'live_particles') > 500
                        and float(c.diagnostics['sim_time_s']) > 0.001, 60.0), c.diagnostics
    print(f'warm-up {time.monotonic() - t0:.1f} s')
    c.spin_for(1.0)
    rss_before = psutil.Process(node.pid).memory_info().rss
    c.events.clear()
    c.clock.clear()
    base = {k: _diag(c, k) for k in ('requests_received', 'requests_injected',
                                     'rejected_requests', 'dropped_requests', 'injected')}

    corpus_file = tmp_path / 'corpus.json'
    corpus_file.write_text(json.dumps(CORPUS))
    tests_dir = Path(__file__).parent
    flood = subprocess.Popen(
        [sys.executable, '-c', f'import sys; sys.path.insert(0, {str(tests_dir)!r}); '
         f'import ros_client; ros_client.flood_main({str(corpus_file)!r}, {RATE}, {SECONDS})'],
        env=install_env(colcon_install, ros_env), stdout=subprocess.PIPE, text=True)
    history_start = len(c.diagnostics_history)
    while flood.poll() is None:
        rclpy.spin_once(c.node, timeout_sec=0.01)
    out, _ = flood.communicate()
    assert flood.returncode == 0, out
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary['rate'] >= 1000.0, summary
    assert summary['seconds'] >= SECONDS
    flood_clock = list(c.clock)

    total = summary['total']
    expected = base['requests_received'] + total
    c.spin_until(lambda: _diag(c, 'requests_received') == expected
                 and _diag(c, 'queued_requests') == 0, 20.0)
    c.spin_until(lambda: _diag(c, 'queued_requests') == 0, 10.0)
    c.spin_for(1.2)  # one more /diagnostics after the last event
    d = c.diagnostics
    assert node.poll() is None, 'the node died'

    # The node's input readers keep all samples (reliable, KEEP_ALL), so DDS slows the sender
    # instead of overwriting requests unread: every one sent reaches the node, and everything
    # the node took is accounted for: received = injected + rejected + dropped.
    counts = {k: _diag(c, k) - base[k] for k in base}
    lost_in_dds = total - counts['requests_received']
    assert lost_in_dds == 0, (lost_in_dds, counts)
    assert (counts['requests_injected'] + counts['rejected_requests']
            + counts['dropped_requests']) == counts['requests_received'], counts
    assert counts['dropped_requests'] > 0, 'the flood should overload the request budget'
    rejected = c.of_type('rejected')
    injected = c.of_type('injected')
    assert len(rejected) == counts['rejected_requests']
    assert len(injected) == counts['requests_injected']
    assert sum(e['count'] for e in injected) == counts['injected']
    assert all(e['field'] is not None and e['reason'] for e in rejected)
    per_reason = {k: int(v) for k, v in d.items() if k.startswith('rejected.')}
    assert sum(per_reason.values()) == _diag(c, 'rejected_requests')

    # valid requests went through, or were shed and counted
    sent = summary['sent']
    valid_sent = sum(n for (topic, item), n in zip(CORPUS, sent, strict=True)
                     if (topic, item) == ('inject', VALID))
    valid_injected = len(c.labelled('valid', {'injected'}))
    assert valid_injected + counts['dropped_requests'] >= valid_sent
    assert valid_injected >= valid_sent - counts['dropped_requests'] and valid_injected > 0
    assert len(c.labelled('inject_cloud', {'injected'})) > 0
    assert len(c.labelled('clicked_point', {'injected'})) > 0
    malformed_sent = sum(n for (topic, item), n in zip(CORPUS, sent, strict=True)
                         if topic == 'inject' and item in MALFORMED)
    assert len([e for e in rejected if e['source'] == 'inject' and e['field'] != 'count']) \
        <= malformed_sent

    # the shedding was said in /diagnostics, and the tick period held
    assert any(x.get('shedding') == 'True' for x in c.diagnostics_history[history_start:])
    # ticks seen on /clock during the flood (the node's own tick_interval_ms_p99 spans its last
    # 300 ticks, which here still hold the warm-up compilation)
    wall, sim = np.array(flood_clock).T
    assert len(wall) > 0.8 * 30 * SECONDS
    intervals_ms = 1e3 * np.diff(wall)
    interval_p99 = float(np.percentile(intervals_ms, 99))
    assert interval_p99 < 2 * PERIOD_MS, interval_p99
    achieved = (sim[-1] - sim[0]) / (wall[-1] - wall[0])
    assert achieved == pytest.approx(RTF, rel=0.2)

    rss_after = psutil.Process(node.pid).memory_info().rss
    growth_mb = (rss_after - rss_before) / 2**20
    assert growth_mb < RSS_GROWTH_MB

    print(f'\nflood: {total} messages in {summary["seconds"]:.2f} s = {summary["rate"]:.0f}/s; '
          f'{lost_in_dds} never taken from DDS; {counts}; '
          f'tick interval p99 {interval_p99:.1f} ms, max {intervals_ms.max():.1f} ms '
          f'(period {PERIOD_MS:.1f}); node tick p99 {d["tick_ms_p99"]} ms; '
          f'/clock RTF {achieved:.4f}; RSS {rss_before / 2**20:.1f} -> '
          f'{rss_after / 2**20:.1f} MB; live {d["live_particles"]}; '
          f'rejections {per_reason}')

    # the bag holds every request received, as received
    out = stop_node(node, signal.SIGINT)
    assert node.returncode == 0, out
    assert 'Traceback' not in out
    assert is_complete(bag)
    topics = [topic for topic, *_ in iter_messages(bag)]
    inputs = sum(topics.count(t) for t in ('/particle_sim/inject', '/particle_sim/inject_cloud',
                                           '/clicked_point'))
    assert inputs == _diag(c, 'requests_received')

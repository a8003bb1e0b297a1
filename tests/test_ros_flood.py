"""A flood of hostile and valid requests at >= 1000 per second while particles are live: the node
stays up, keeps simulating, bounds its memory, and accounts for every request.

The flood comes from another process (`ros_client.flood_main`) cycling through a corpus of
malformed requests on all three inputs, valid ones, and "heavy" ones (20 000 particles over the
live cap: each costs ~1 ms to sample before the cap refuses it, ~8 ms on a loaded machine). Half
the messages are heavy, so the node's request budget (a quarter of each 33 ms tick) cannot keep
up: on the quiet machine the node takes requests faster than it applies them, the queue fills
and the node sheds requests (dropped, counted, "shedding" in /diagnostics), not ticks. On a
loaded one it takes them no faster than it applies them (~50 a second), DDS holds the rest, and
nothing needs dropping; `test_a_full_queue_sheds_requests_and_says_so` drives the shedding
itself, whatever the machine.

Nothing is lost on the way: the flood's writers and the node's readers keep every sample
(reliable, KEEP_ALL), so a node that takes requests slower than they come (on a loaded machine:
~50 a second) holds them in DDS until it takes them, and the test waits while it does. Every
message sent on each topic is then in the node's bag, and received = injected + rejected +
dropped.

The simulation keeps its pace: the real-time factor achieved on /clock during the flood is
compared with the one just before it, on the same machine at the same load (not with the wall
clock: on a busy machine ticks are late whatever the flood does), and with what the node reports
in /diagnostics.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
import psutil
import pytest
import rclpy
from conftest import install_env
from ros_client import FLOOD_TOPICS, Client, connected_client, start_node, stop_node

from particle_sim.recording.mcap_reader import is_complete, iter_messages

pytestmark = [pytest.mark.ros, pytest.mark.slow,
              pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning")]

DOMAIN_RANGE = (141, 180)
RTF = 0.0005  # particles live through the flood (the inner vortex carries them out slowly)
RATE = 1200.0  # messages per second asked of the flood process
SECONDS = 3.0
PERIOD_MS = 1e3 / 30.0
STALL_S = 60.0  # the node took no request for this long: it lost them, or stopped
# /clock's real-time factor during the flood over the one before it, at least: 1.0 on the quiet
# machine; 0.68 seen at load average 8 (the flood's callbacks take CPU the engine had), where a
# node whose ticks starved would show a fraction of it
RTF_KEPT = 0.5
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


def _rtf(clock: list[tuple[float, float]]) -> float:
    """Simulated over wall seconds between the first and the last /clock seen."""
    wall, sim = np.array(clock).T
    return (sim[-1] - sim[0]) / (wall[-1] - wall[0])


def _wait_taken(c: Client, expected: int) -> bool:
    """Spin until the node has received `expected` requests, for as long as it makes progress
    (it takes what DDS holds for it as fast as its executor can)."""
    last, since = -1, time.monotonic()
    while _diag(c, 'requests_received') != expected or _diag(c, 'queued_requests') != 0:
        if _diag(c, 'requests_received') != last:
            last, since = _diag(c, 'requests_received'), time.monotonic()
        elif time.monotonic() - since > STALL_S:
            return False
        rclpy.spin_once(c.node, timeout_sec=0.05)
    return True


def test_flood(node, client, colcon_install, ros_env, tmp_path, bag):
    c = client
    c.send('{count: 1000, position: {r: 0.35, z: 0.6}, spread: {r: 0.5, theta: 6.283, z: 0.8}, '
           'diameter: 1.0e-6, label: live}')
    assert c.spin_until(lambda: c.labelled('live', {'injected'}), 45.0)
    t_live = time.monotonic()
    assert c.spin_until(lambda: _diag(c, 'live_particles') > 500
                        and float(c.diagnostics['sim_time_s']) > 0.001, 90.0), \
        (time.monotonic() - t_live, c.diagnostics_history[-5:])
    c.clock.clear()
    c.spin_for(3.0)
    rtf_before = _rtf(c.clock)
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
    assert all(summary['acked'].values()), summary  # the node's readers have every message
    flood_clock = list(c.clock)

    total = summary['total']
    t_flood_end = time.monotonic()
    assert _wait_taken(c, base['requests_received'] + total), (
        base['requests_received'] + total, {k: c.diagnostics[k] for k in (
            'requests_received', 'queued_requests', 'dropped_requests', 'tick_ms_p99')})
    taken_s = time.monotonic() - t_flood_end
    c.spin_for(1.2)  # one more /diagnostics after the last event
    d = c.diagnostics
    assert node.poll() is None, 'the node died'

    # every request sent reached the node, and everything it took is accounted for
    counts = {k: _diag(c, k) - base[k] for k in base}
    lost = total - counts['requests_received']
    assert lost == 0, (lost, counts)
    assert (counts['requests_injected'] + counts['rejected_requests']
            + counts['dropped_requests']) == counts['requests_received'], counts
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

    # the shedding was said in /diagnostics, and the simulation kept its pace: /clock's
    # real-time factor during the flood against the one before it, and against the node's own
    shed = any(x.get('shedding') == 'True' for x in c.diagnostics_history[history_start:])
    assert shed == (counts['dropped_requests'] > 0)
    rtf_flood = _rtf(flood_clock)
    assert rtf_flood >= RTF_KEPT * rtf_before, (rtf_flood, rtf_before)
    reported = [float(x['real_time_factor_achieved'])
                for x in c.diagnostics_history[history_start:]]
    assert min(reported) <= rtf_flood * 1.5 and max(reported) >= rtf_flood / 1.5, \
        (reported, rtf_flood)
    intervals_ms = 1e3 * np.diff(np.array(flood_clock)[:, 0])

    rss_after = psutil.Process(node.pid).memory_info().rss
    growth_mb = (rss_after - rss_before) / 2**20
    assert growth_mb < RSS_GROWTH_MB

    print(f'\nflood: {total} messages in {summary["seconds"]:.2f} s = {summary["rate"]:.0f}/s '
          f'({summary["per_topic"]}); all taken {taken_s:.1f} s after its end, {lost} lost; '
          f'{counts}; /clock RTF {rtf_before:.3g} before, {rtf_flood:.3g} during (reported '
          f'{min(reported):.3g}-{max(reported):.3g}); tick interval p99 '
          f'{np.percentile(intervals_ms, 99):.1f} ms, max {intervals_ms.max():.1f} ms (period '
          f'{PERIOD_MS:.1f}); node tick p99 {d["tick_ms_p99"]} ms; RSS '
          f'{rss_before / 2**20:.1f} -> {rss_after / 2**20:.1f} MB; live {d["live_particles"]}; '
          f'rejections {per_reason}; load average {os.getloadavg()[0]:.1f}')

    # the bag holds every request received, as received: every message sent on each topic
    out = stop_node(node, signal.SIGINT)
    assert node.returncode == 0, out
    assert 'Traceback' not in out
    assert is_complete(bag)
    topics = Counter(topic for topic, *_ in iter_messages(bag))
    ours = Counter({'inject': 1})  # the `live` request
    for key, (_, name) in FLOOD_TOPICS.items():
        assert topics[name] == summary['per_topic'][key] + ours[key], (key, topics)


def test_a_full_queue_sheds_requests_and_says_so(ros_env):
    """Past MAX_QUEUED_REQUESTS waiting, a request is dropped unparsed and counted, and
    /diagnostics says "shedding" (WARN). Driven through the node's own callback, in this
    process, so that the queue fills whatever this machine's speed."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from rclpy.parameter import Parameter
    from std_msgs.msg import String

    from particle_sim.ros.node import MAX_QUEUED_REQUESTS, ParticleSimNode

    context = rclpy.Context()  # this module's client holds the default one
    rclpy.init(context=context)
    try:
        node = ParticleSimNode(context=context,
                               parameter_overrides=[Parameter('max_particles', value=3000)])
        listener = rclpy.create_node('particle_sim_flood_listener', context=context)
        executor = rclpy.executors.SingleThreadedExecutor(context=context)
        executor.add_node(listener)
        reports: list = []
        listener.create_subscription(DiagnosticArray, '/diagnostics', reports.append, 10)
        extra = 7
        for _ in range(MAX_QUEUED_REQUESTS + extra):
            node._on_inject(String(data=VALID))
        assert node.counts['received'] == MAX_QUEUED_REQUESTS + extra
        assert node.counts['dropped'] == extra
        deadline = time.monotonic() + 60.0
        while node._pub_diagnostics.get_subscription_count() == 0 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        node._publish_diagnostics(0)  # once: `shedding` says whether drops came since the last
        while not reports and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert reports, 'no /diagnostics'
        status = reports[0].status[0]
        values = {kv.key: kv.value for kv in status.values}
        assert values['dropped_requests'] == str(extra) and values['shedding'] == 'True'
        assert values['queued_requests'] == str(MAX_QUEUED_REQUESTS)
        assert status.level == DiagnosticStatus.WARN and 'shedding' in status.message
        node.close_recorders()
        node.destroy_node()
        executor.shutdown()
        listener.destroy_node()
    finally:
        rclpy.shutdown(context=context)

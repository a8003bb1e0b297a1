"""Soak: the node for an hour at 30 Hz with churn, recording a split bag; nothing may be lost.

The node (`particle_sim_node`, BV reference case) runs as its own process on its own
ROS_DOMAIN_ID with localhost discovery, recording a rosbag2 bag directory (`record.bag`, split by
`--max-bag-size` / `--max-bag-duration`, the cloud at `--cloud-rate`). This client:

- sends an injection request every second (log-uniform 1-50 um spread over the chamber, sized
  to hold about `--target-live` particles live; they exit), every tenth one 20 particles thrown
  at the wall (wall impacts), and one malformed request a minute (`--bad-every`: it must be
  rejected, not lost);
- every `--every` seconds either pauses the node for 5 s or changes a run-time parameter
  (`forces.saffman`, alternately off and on);
- logs, every `--log-every` seconds, one row to `OUT/soak.csv` (flushed, so a cut-short run keeps
  its data): node RSS (from /proc), tick p50/p99 (the node's /diagnostics: its last 300 ticks;
  the row holds the median and the worst of the reports since the last row), live particles,
  achieved real-time factor, bag bytes and splits, requests sent and the node's counts;
- at the end stops the node with SIGINT, accounts for every request (sent = injected + rejected
  + dropped in the node's counts; every valid request's label in an `injected` event, as the
  client received them and in the bag), reads every message of the bag directory back with
  `rosbags` (as many as metadata.yaml declares; every request in the bag once), and writes
  `OUT/soak.json` and the plot `OUT/soak.png`.

    .venv/bin/python bench/soak.py --minutes 60 --out runs/soak --domain 199
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import SetBool

REPO = Path(__file__).resolve().parents[1]
INJECT, EVENTS = '/particle_sim/inject', '/particle_sim/events'
REQUEST = ('{{count: {count}, position: {{r: 0.5, z: 2.5}}, spread: {{r: 0.9, theta: 6.283, '
           'z: 4.9}}, diameter: {{min: 1.0e-6, max: 50.0e-6, distribution: log-uniform}}, '
           'label: soak-{i}}}')
WALL_REQUEST = ('{{count: 20, position: {{r: 0.95, theta: 0.0, z: 2.5}}, spread: {{z: 2.0}}, '
                'velocity: [20.0, 0.0, 0.0], diameter: 50.0e-6, density: 2500.0, '
                'label: soak-{i}}}')
BAD_REQUEST = '{{count: -1, label: soak-bad-{i}}}'
COLUMNS = ('minute', 'rss_mb', 'tick_ms_p50', 'tick_ms_p99', 'tick_ms_p99_worst', 'live',
           'real_time_factor_achieved', 'bag_mb', 'bag_splits', 'requests_sent',
           'requests_received', 'requests_injected', 'rejected_requests', 'dropped_requests',
           'paused')


class SoakClient:
    """The soak's side of the graph: requests out; events and /diagnostics in; pause and
    parameter service clients."""

    def __init__(self) -> None:
        n = self.node = rclpy.create_node('particle_sim_soak')
        reliable = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.inject = n.create_publisher(String, INJECT, reliable)
        n.create_subscription(String, EVENTS, self.on_event, reliable)
        n.create_subscription(DiagnosticArray, '/diagnostics', self.on_diagnostics, 10)
        self.pause = n.create_client(SetBool, '/particle_sim/pause')
        self.set_parameters = n.create_client(SetParameters, '/particle_sim/set_parameters')
        self.event_counts: Counter[str] = Counter()
        self.injected_labels: Counter[str] = Counter()
        self.diagnostics: dict[str, str] = {}
        self.reports: list[dict[str, str]] = []  # /diagnostics since the last log row

    def on_event(self, msg: String) -> None:
        event = json.loads(msg.data)
        self.event_counts[event['type']] += 1
        if event['type'] == 'injected':
            self.injected_labels[event['label']] += 1

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == 'particle_sim: simulation':
                self.diagnostics = {kv.key: kv.value for kv in status.values}
                self.reports.append(self.diagnostics)

    def spin_until(self, predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            rclpy.spin_once(self.node, timeout_sec=0.01)
            if predicate():
                return True
        return False

    def call(self, client, request):
        assert client.wait_for_service(timeout_sec=30.0), f'no service {client.srv_name}'
        future = client.call_async(request)
        assert self.spin_until(future.done, 30.0), f'{client.srv_name} did not answer'
        return future.result()

    def set_param(self, name: str, value) -> bool:
        msg = Parameter(name, value=value).to_parameter_msg()
        request = SetParameters.Request(parameters=[ParameterMsg(name=msg.name,
                                                                 value=msg.value)])
        return self.call(self.set_parameters, request).results[0].successful


def node_command(args, bag: Path) -> list[str]:
    overrides = {
        'publish_rate': float(args.rate), 'real_time_factor': float(args.rtf),
        'record.bag': str(bag), 'record.max_bag_size': int(args.max_bag_size),
        'record.max_bag_duration': float(args.max_bag_duration),
        'record.cloud_rate': float(args.cloud_rate),
        'markers.max_particles': int(args.markers), 'markers.rate': float(args.markers_rate),
    }
    node = [str(Path(sys.executable).with_name('particle_sim_node'))]
    if args.glibc_default:  # node.main without node_start, so without its mmap threshold
        node = [sys.executable, '-c', 'import sys; from particle_sim.ros.node import main; '
                'main(sys.argv)']
    if args.heap:
        node = [sys.executable, str(REPO / 'bench' / 'traced_node.py'), str(args.out / 'heap'),
                str(args.log_every)]
    cmd = node + ['--ros-args', '--params-file', str(REPO / 'msg_configs' / 'bv_reference.yaml')]
    for name, value in overrides.items():
        cmd += ['-p', f'{name}:={value!r}' if isinstance(value, float) else f'{name}:={value}']
    return cmd


def rss_mb(pid: int) -> float:
    """Resident set size of process `pid`, MB (VmRSS in /proc/PID/status)."""
    for line in Path(f'/proc/{pid}/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024
    raise RuntimeError(f'no VmRSS for pid {pid}')


def bag_size(bag: Path) -> tuple[int, int]:
    """Bytes in the bag directory and its number of .mcap splits."""
    files = [p for p in bag.iterdir() if p.is_file()] if bag.exists() else []
    total = 0
    for p in files:
        try:
            total += p.stat().st_size
        except FileNotFoundError:  # the metadata's temporary file, renamed meanwhile
            pass
    return total, sum(p.suffix == '.mcap' for p in files)


def log_row(client: SoakClient, writer, file, start: float, pid: int, bag: Path, sent: int,
            paused: bool) -> dict:
    reports = client.reports or [client.diagnostics]
    client.reports = []
    p50s = sorted(float(r['tick_ms_p50']) for r in reports)
    p99s = sorted(float(r['tick_ms_p99']) for r in reports)
    d = client.diagnostics
    size, splits = bag_size(bag)
    row = {
        'minute': round((time.monotonic() - start) / 60, 3), 'rss_mb': round(rss_mb(pid), 1),
        'tick_ms_p50': p50s[len(p50s) // 2], 'tick_ms_p99': p99s[len(p99s) // 2],
        'tick_ms_p99_worst': p99s[-1], 'live': int(d['live_particles']),
        'real_time_factor_achieved': float(d['real_time_factor_achieved']),
        'bag_mb': round(size / 1e6, 1), 'bag_splits': splits, 'requests_sent': sent,
        'requests_received': int(d['requests_received']),
        'requests_injected': int(d['requests_injected']),
        'rejected_requests': int(d['rejected_requests']),
        'dropped_requests': int(d['dropped_requests']), 'paused': int(paused),
    }
    writer.writerow(row)
    file.flush()
    print(' '.join(f'{k}={v}' for k, v in row.items()), flush=True)
    return row


def drive(args, client: SoakClient, proc: subprocess.Popen, bag: Path, out: Path) -> dict:
    """The churn loop; returns what was sent and the last diagnostics."""
    assert client.spin_until(lambda: client.inject.get_subscription_count() > 0
                             and client.diagnostics, 600.0), 'the node did not come up'
    sent_valid: list[str] = []
    sent_bad = 0
    start = time.monotonic()
    end = start + 60.0 * args.minutes
    next_request, next_row, next_action = start, start + args.log_every, start + args.every
    action, resume_at = 0, None
    with open(out / 'soak.csv', 'w', newline='') as file:
        writer = csv.DictWriter(file, COLUMNS)
        writer.writeheader()
        while (now := time.monotonic()) < end:
            client.spin_until(lambda: False, 0.02)
            if now >= next_request:
                next_request += 1.0
                i = len(sent_valid) + sent_bad
                if i % args.bad_every == args.bad_every - 1:
                    text, sent_bad = BAD_REQUEST.format(i=i), sent_bad + 1
                elif i % 10 == 5:
                    text = WALL_REQUEST.format(i=i)
                    sent_valid.append(text)
                else:
                    live = int(client.diagnostics['live_particles'])
                    count = min(max(args.feed + (args.target_live - live) // 20, 1), 5000)
                    text = REQUEST.format(count=count, i=i)
                    sent_valid.append(text)
                client.inject.publish(String(data=text))
            if resume_at is not None and now >= resume_at:
                assert client.call(client.pause, SetBool.Request(data=False)).success
                resume_at = None
            if now >= next_action:
                next_action += args.every
                if action % 2 == 0:
                    assert client.call(client.pause, SetBool.Request(data=True)).success
                    resume_at = now + 5.0
                else:
                    assert client.set_param('forces.saffman', action % 4 != 1)
                action += 1
            if now >= next_row:
                next_row += args.log_every
                log_row(client, writer, file, start, proc.pid, bag,
                        len(sent_valid) + sent_bad, resume_at is not None)
        if resume_at is not None:
            assert client.call(client.pause, SetBool.Request(data=False)).success
        total = len(sent_valid) + sent_bad
        # Until the node has applied everything: its counts then account for every request.
        client.spin_until(lambda: int(client.diagnostics['requests_received']) == total
                          and int(client.diagnostics['queued_requests']) == 0, 30.0)
        client.spin_until(lambda: False, 2.0)
        log_row(client, writer, file, start, proc.pid, bag, total, False)
    return {'sent_valid': sent_valid, 'sent_bad': sent_bad, 'actions': action,
            'wall_s': time.monotonic() - start, 'diagnostics': dict(client.diagnostics)}


def read_back(bag: Path) -> dict:
    """Every message of the bag directory through rosbags: counts, requests, injected labels."""
    import yaml
    from rosbags.rosbag2 import Reader

    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts: Counter[str] = Counter()
    requests: Counter[str] = Counter()
    injected: Counter[str] = Counter()
    start = time.monotonic()
    with Reader(bag) as reader:
        declared = reader.message_count
        for connection, _, raw in reader.messages():
            counts[connection.topic] += 1
            if connection.topic in (INJECT, EVENTS):
                n = int.from_bytes(raw[4:8], 'little')  # CDR string: header, length, text, NUL
                text = bytes(raw[8:8 + n - 1]).decode()
                if connection.topic == INJECT:
                    requests[text] += 1
                elif (event := json.loads(text))['type'] == 'injected':
                    injected[event['label']] += 1
    return {'declared': declared, 'metadata_message_count': meta['message_count'],
            'read': sum(counts.values()), 'by_topic': dict(counts), 'requests': requests,
            'injected_labels': injected, 'splits': len(meta['relative_file_paths']),
            'read_s': time.monotonic() - start}


def plot(out: Path) -> None:
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    with open(out / 'soak.csv') as f:
        rows = list(csv.DictReader(f))
    t = [float(r['minute']) for r in rows]

    def col(name):
        return [float(r[name]) for r in rows]

    fig, axes = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
    axes[0].plot(t, col('rss_mb'))
    axes[0].set_ylabel('node RSS (MB)')
    axes[1].plot(t, col('tick_ms_p50'), label='p50')
    axes[1].plot(t, col('tick_ms_p99'), label='p99 (median of reports)')
    axes[1].plot(t, col('tick_ms_p99_worst'), label='p99 (worst report)', alpha=0.6)
    axes[1].axhline(1e3 / 30, color='k', lw=0.8, ls='--', label='30 Hz period')
    axes[1].set_ylabel('tick time (ms)')
    axes[1].legend(fontsize=8)
    axes[2].plot(t, [v / 1e3 for v in col('bag_mb')])
    axes[2].set_ylabel('bag directory (GB)')
    axes[3].plot(t, col('live'))
    axes[3].set_ylabel('live particles')
    axes[3].set_xlabel('minutes')
    fig.suptitle('particle_sim soak: BV reference, 30 Hz, split bag recording')
    fig.tight_layout()
    fig.savefig(out / 'soak.png', dpi=100)


def account(driven: dict, received: dict, bag: dict, bad_every: int) -> dict:
    """Every request accounted for, every recorded message read: the checks, True when held."""
    d = driven['diagnostics']
    sent = len(driven['sent_valid']) + driven['sent_bad']
    labels = Counter(t.rsplit('label: ', 1)[1].rstrip('}') for t in driven['sent_valid'])
    return {
        'node_received_every_request': int(d['requests_received']) == sent,
        'node_counts_add_up': int(d['requests_received']) == int(d['requests_injected'])
        + int(d['rejected_requests']) + int(d['dropped_requests']),
        'every_valid_request_injected_once': received['injected_labels'] == labels,
        'bad_requests_rejected': int(d['rejected_requests']) == driven['sent_bad'],
        'bag_read_equals_declared': bag['read'] == bag['declared']
        == bag['metadata_message_count'],
        'every_request_in_bag_once': bag['requests'] == Counter(
            driven['sent_valid']
            + [BAD_REQUEST.format(i=i) for i in range(bad_every - 1, sent, bad_every)]),
        'every_injection_in_bag_once': bag['injected_labels'] == labels,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--minutes', type=float, default=60.0)
    parser.add_argument('--out', type=Path, default=REPO / 'runs' / 'soak')
    parser.add_argument('--domain', type=int, default=199, help='ROS_DOMAIN_ID')
    parser.add_argument('--rate', type=float, default=30.0, help='publish_rate, Hz')
    parser.add_argument('--rtf', type=float, default=0.001, help='real_time_factor')
    parser.add_argument('--target-live', type=int, default=12000)
    parser.add_argument('--feed', type=int, default=250, help='particles per request at target')
    parser.add_argument('--bad-every', type=int, default=60,
                        help='every Nth request is malformed (it must be rejected)')
    parser.add_argument('--every', type=float, default=150.0,
                        help='s between interventions (pause, parameter change)')
    parser.add_argument('--log-every', type=float, default=60.0, help='s between rows')
    parser.add_argument('--max-bag-size', type=int, default=256_000_000)
    parser.add_argument('--max-bag-duration', type=float, default=600.0)
    parser.add_argument('--cloud-rate', type=float, default=5.0)
    parser.add_argument('--markers', type=int, default=2000, help='markers.max_particles')
    parser.add_argument('--markers-rate', type=float, default=5.0)
    parser.add_argument('--glibc-default', action='store_true',
                        help="start the node without fixing glibc's mmap threshold (the "
                        'comparison for ros/node_start.fix_mmap_threshold)')
    parser.add_argument('--heap', action='store_true',
                        help='run the node under tracemalloc (bench/traced_node.py): '
                        'OUT/heap/heap.csv and heap_growth.txt every --log-every s')
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    bag = args.out / 'bag'
    if bag.exists():
        parser.error(f'{bag} exists: choose another --out')
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(args.domain))
    started = time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())
    with open(args.out / 'node.log', 'w') as log:
        proc = subprocess.Popen(node_command(args, bag), stdout=log, stderr=subprocess.STDOUT)
        rclpy.init()
        try:
            client = SoakClient()
            driven = drive(args, client, proc, bag, args.out)
            received = {'injected_labels': client.injected_labels,
                        'events': dict(client.event_counts)}
            client.node.destroy_node()
        finally:
            rclpy.try_shutdown()
            proc.send_signal(signal.SIGINT)
            returncode = proc.wait(timeout=300)
    bag_result = read_back(bag)
    checks = account(driven, received, bag_result, args.bad_every)
    plot(args.out)
    summary = {
        'started': started, 'minutes': args.minutes, 'wall_s': round(driven['wall_s'], 1),
        'node_exit_status': returncode, 'load_average_end': os.getloadavg(),
        'args': {k: str(v) for k, v in vars(args).items()},
        'requests_sent': len(driven['sent_valid']) + driven['sent_bad'],
        'bad_requests_sent': driven['sent_bad'], 'interventions': driven['actions'],
        'node_diagnostics_at_end': driven['diagnostics'], 'events_received': received['events'],
        'bag': {k: v for k, v in bag_result.items()
                if k not in ('requests', 'injected_labels')},
        'bag_bytes': bag_size(bag)[0], 'checks': checks, 'ok': all(checks.values()),
    }
    (args.out / 'soak.json').write_text(json.dumps(summary, indent=2))
    print(json.dumps({'checks': checks, 'bag': summary['bag']}, indent=2))
    sys.exit(0 if summary['ok'] and returncode == 0 else 1)


if __name__ == '__main__':
    main()

"""Node benchmark (SPEC §7): tick time and injection latency of `particle_sim_node` with many live
particles on the BV reference case, recording MCAP.

Two phases, against the node started as its own process (localhost discovery, a random domain):

1. stream: the node paused with `--n` live particles (default 100 000): every tick still
   applies requests and serialises, publishes and records the whole cloud, markers and clock, so
   this is the node's cost around the engine. Tick time p50/p99 come from the node's
   /diagnostics (its last 300 ticks), and the request-to-first-appearance latency is measured
   here: publish a one-particle request, wait for its id in `~/particles`.
2. run: the node running at `--rtf` with `--feed` particles injected every tick, so the live
   count reaches the steady state of the flow's residence time; tick time, achieved real-time
   factor and live count from /diagnostics.

    .venv/bin/python bench/node.py [--n 100000] [--rate 30] [--rtf 1] [--feed 100] [--json]
        [--set NAME=VALUE ...]   (node parameters, e.g. --set step_fraction=1.0)
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

REPO = Path(__file__).resolve().parents[1]
SPREAD = 'position: {r: 0.5, z: 2.5}, spread: {r: 0.9, theta: 6.283, z: 4.9}'


class Bench:
    def __init__(self) -> None:
        self.node = rclpy.create_node('particle_sim_bench')
        self.diagnostics: dict[str, str] = {}
        self.width = 0
        self.max_id = -1
        self.clouds = 0
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self.on_diagnostics, qos)
        self.node.create_subscription(PointCloud2, '/particle_sim/particles', self.on_cloud, 5)
        self.inject = self.node.create_publisher(String, '/particle_sim/inject', qos)
        self.pause = self.node.create_client(SetBool, '/particle_sim/pause')

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        self.diagnostics = {kv.key: kv.value for kv in msg.status[0].values}

    def on_cloud(self, msg: PointCloud2) -> None:
        self.clouds += 1
        self.width = msg.width
        if msg.width:
            ids = np.frombuffer(msg.data, np.uint32).reshape(-1, 8)[:, 7]
            self.max_id = int(ids.max())

    def spin_until(self, predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            rclpy.spin_once(self.node, timeout_sec=0.005)
            if predicate():
                return True
        return False

    def set_paused(self, paused: bool) -> None:
        assert self.pause.wait_for_service(timeout_sec=300.0), 'no node'  # a first start compiles
        future = self.pause.call_async(SetBool.Request(data=paused))
        assert self.spin_until(future.done, 10.0)

    def fresh_diagnostics(self, seconds: float) -> dict[str, str]:
        """Spin `seconds`, then wait for the next /diagnostics and return it."""
        self.spin_until(lambda: False, seconds)
        self.diagnostics = {}
        assert self.spin_until(lambda: bool(self.diagnostics), 30.0), 'no diagnostics'
        return self.diagnostics


def _node_command(args, mcap: Path) -> list[str]:
    cmd = [str(Path(sys.executable).with_name('particle_sim_node')), '--ros-args',
           '--params-file', str(REPO / 'msg_configs' / 'bv_reference.yaml'),
           '-p', f'publish_rate:={float(args.rate)!r}',
           '-p', f'real_time_factor:={float(args.rtf)!r}',
           '-p', f'max_particles:={max(200_000, 2 * args.n)}',
           '-p', f'max_request_count:={max(100_000, args.n)}']
    if not args.no_record:
        cmd += ['-p', f'record.mcap:={mcap}']
    for assignment in args.set:
        cmd += ['-p', assignment.replace('=', ':=', 1)]
    return cmd


def _stats(d: dict[str, str]) -> dict[str, float]:
    keys = ('live_particles', 'tick_ms_p50', 'tick_ms_p99', 'real_time_factor_achieved')
    return {k: float(d[k]) for k in keys}


def run(args) -> dict:
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                      ROS_DOMAIN_ID=str(random.randint(1, 100)))
    out_dir = Path(tempfile.mkdtemp(prefix='particle_sim_bench_'))
    mcap = out_dir / 'bench.mcap'
    proc = subprocess.Popen(_node_command(args, mcap), stdout=subprocess.DEVNULL)
    rclpy.init()
    try:
        b = Bench()
        b.set_paused(True)
        assert b.spin_until(lambda: b.inject.get_subscription_count() > 0, 30.0)
        b.inject.publish(String(data=f'{{count: {args.n}, {SPREAD}, label: bench}}'))
        assert b.spin_until(lambda: b.width >= args.n, 120.0), 'particles did not appear'
        stream = _stats(b.fresh_diagnostics(args.duration))
        latencies = []
        for i in range(args.probes):
            expected = args.n + i
            start = time.perf_counter()
            b.inject.publish(String(data=f'{{count: 1, position: {{r: 0.5, z: 2.5}}, '
                                         f'label: probe-{i}}}'))
            assert b.spin_until(lambda e=expected: b.max_id >= e, 10.0), 'probe not seen'
            latencies.append(time.perf_counter() - start)
            b.spin_until(lambda: False, 0.05)
        stream['latency_ms_p50'], stream['latency_ms_max'] = (
            1e3 * float(np.median(latencies)), 1e3 * max(latencies))
        stream['latency_ticks_max'] = max(latencies) * args.rate

        clear = b.node.create_client(Trigger, '/particle_sim/clear')
        assert clear.wait_for_service(timeout_sec=10.0)
        future = clear.call_async(Trigger.Request())
        assert b.spin_until(future.done, 10.0)
        b.set_paused(False)
        feed = String(data=f'{{count: {args.feed}, {SPREAD}, label: feed}}')
        deadline = time.monotonic() + args.duration
        next_feed = time.monotonic()
        while time.monotonic() < deadline:
            if time.monotonic() >= next_feed:
                b.inject.publish(feed)
                next_feed += 1.0 / args.rate
            rclpy.spin_once(b.node, timeout_sec=0.002)
        running = _stats(b.fresh_diagnostics(0.0))
        b.node.destroy_node()
    finally:
        rclpy.try_shutdown()
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
    return {'n': args.n, 'rate_hz': args.rate, 'real_time_factor': args.rtf,
            'recording_mcap': not args.no_record,
            'mcap_bytes': mcap.stat().st_size if mcap.exists() else 0,
            'overrides': args.set, 'stream': stream,
            'run': dict(running, feed_per_tick=args.feed)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--n', type=int, default=100_000, help='live particles (stream phase)')
    parser.add_argument('--rate', type=float, default=30.0, help='publish_rate, Hz')
    parser.add_argument('--rtf', type=float, default=1.0, help='real_time_factor')
    parser.add_argument('--feed', type=int, default=100,
                        help='particles injected per tick in the run phase')
    parser.add_argument('--duration', type=float, default=12.0, help='s per phase')
    parser.add_argument('--probes', type=int, default=20, help='latency probes')
    parser.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                        help='node parameter override (repeatable)')
    parser.add_argument('--no-record', action='store_true', help='do not record MCAP')
    parser.add_argument('--json', action='store_true', help='print JSON only')
    args = parser.parse_args()
    result = run(args)
    if args.json:
        print(json.dumps(result, indent=2))
        return
    s, r = result['stream'], result['run']
    print(f"node, BV reference, {args.rate:g} Hz, MCAP {'on' if not args.no_record else 'off'}"
          + (f", overrides {' '.join(args.set)}" if args.set else ''))
    print(f"stream (paused, {s['live_particles']:.0f} live): tick p50 {s['tick_ms_p50']:.1f} ms, "
          f"p99 {s['tick_ms_p99']:.1f} ms (period {1e3 / args.rate:.1f} ms); request to first "
          f"appearance p50 {s['latency_ms_p50']:.1f} ms, max {s['latency_ms_max']:.1f} ms "
          f"({s['latency_ticks_max']:.2f} ticks)")
    print(f"run (RTF {args.rtf:g}, {args.feed} injected per tick, {r['live_particles']:.0f} "
          f"live): tick p50 {r['tick_ms_p50']:.1f} ms, p99 {r['tick_ms_p99']:.1f} ms, achieved "
          f"real-time factor {r['real_time_factor_achieved']:.3g}")


if __name__ == '__main__':
    main()

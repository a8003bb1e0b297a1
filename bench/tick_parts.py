"""Per-tick cost of each part of the node's tick (issue 16): the real ParticleSimNode in this
process (bv_reference.yaml, recording MCAP as the node does), N particles of the 1-50 um mix,
its tick callback driven at the publish rate; every part is timed by wrapping the node's own
objects, and the CPU of the main and MCAP writer threads is read from /proc (Linux).

The engine is paused by default (the tick then does everything but advance); `--run` advances
it, and `--division K` fixes the pacer's step division so that runs compare equal engine work.
`--subscriber` starts a process subscribing to the cloud and the markers (publishing to a
subscriber costs the publisher a copy). `--trace` prints every tick from the release (the pacer's
step division, the engine's ms, its steps per particle) and the medians of the engine's ms over
ticks 30-90 and 90-: with the pacer free it also gives node_live's verdict in-process, the
achieved real-time factor over the last 60 ticks. Times are wall time inside the tick (ms per tick,
averaged over all ticks, so a 10 Hz part counts a third; `session.frame` includes the cloud's
bytes, its publishing and recording), but for the engine's advance, which the node runs between
ticks on its engine thread (`ros.pacing`; the tick waits for it only when it is late); on a
shared machine report the load.

    .venv/bin/python bench/tick_parts.py [--n 20000] [--ticks 150] [--run] [--division K]
        [--subscriber] [--trace] [--json]
"""

from __future__ import annotations

import argparse
import collections
import functools
import json
import os
import random
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
MIX = ('{count: %d, position: {r: 0.5, theta: 0.0, z: 0.001}, spread: {r: 0.8, theta: 6.283, '
       'z: 0.0}, diameter: {min: 1.0e-6, max: 50.0e-6, distribution: log-uniform}, label: live}')
WARM_TICKS = 30  # ticks before timing: the trails fill, the subscriber is matched
SUBSCRIBER = """
import sys, time, rclpy
from sensor_msgs.msg import PointCloud2
from visualization_msgs.msg import MarkerArray
rclpy.init()
node = rclpy.create_node('tick_parts_subscriber')
node.create_subscription(PointCloud2, '/particle_sim/particles', lambda msg: None, 5)
if sys.argv[2:] != ['cloud']:  # the markers too, unless only the cloud is asked for
    node.create_subscription(MarkerArray, '/particle_sim/markers', lambda msg: None, 5)
end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < end:
    rclpy.spin_once(node, timeout_sec=0.05)
"""


def thread_cpu_s(tid: int | None) -> float:
    """CPU seconds (user + system) a thread of this process used so far (0 without it)."""
    if tid is None:
        return 0.0
    fields = Path(f'/proc/self/task/{tid}/stat').read_text().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


class PartTimer:
    """Wall time and calls of wrapped callables, by label."""

    def __init__(self) -> None:
        self.seconds: collections.Counter[str] = collections.Counter()
        self.calls: collections.Counter[str] = collections.Counter()

    def wrap(self, owner, name: str, label: str) -> None:
        f = getattr(owner, name)

        @functools.wraps(f)
        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return f(*args, **kwargs)
            finally:
                self.seconds[label] += time.perf_counter() - start
                self.calls[label] += 1

        setattr(owner, name, timed)

    def clear(self) -> None:
        self.seconds.clear()
        self.calls.clear()


def instrument(node, session_module) -> PartTimer:
    timer = PartTimer()
    for owner, name, label in [
            (node.pacer, 'advance', 'engine advance'), (node.intake, 'apply', 'intake.apply'),
            (node.board, 'events', 'board.events'), (node.board, 'frame', 'board.frame (trails)'),
            (node.board, 'markers', 'board.markers (build)'),
            (node.session, 'particle_events', 'session.particle_events'),
            (node.session, 'frame', 'session.frame (cloud, clock: build, publish, record)'),
            (node.session, 'record', 'session.record (queue to the writer)'),
            (node, '_publish_diagnostics', 'diagnostics'),
            (node.sim.hot_spots, 'surface_cells', 'hot_spots.surface_cells'),
            (session_module, 'particle_cloud', 'particle_cloud (bytes)')]:
        timer.wrap(owner, name, label)
    for key in ('particles', 'markers', 'events', 'clock'):
        timer.wrap(node._pubs[key], 'publish', f'publish {key}')
    return timer


def measure(args) -> dict:
    import rclpy
    from rclpy.parameter import Parameter

    import particle_sim.recording.session as session_module
    from particle_sim.engine.request import parse_request
    from particle_sim.ros.node import ParticleSimNode

    mcap = Path(tempfile.mkdtemp(prefix='tick_parts_')) / 'tick_parts.mcap'
    rclpy.init(args=['--ros-args', '--params-file',
                     str(REPO / 'msg_configs' / 'bv_reference.yaml')])
    node = ParticleSimNode(parameter_overrides=[Parameter('record.mcap', value=str(mcap))])
    subscriber = None
    try:
        if args.division is not None:
            node.pacer.division = args.division
            node.pacer._pace = lambda *_: None  # keep the step fixed
        node.paused = not args.run
        if args.subscriber:
            subscriber = subprocess.Popen([sys.executable, '-c', SUBSCRIBER,
                                           str(args.ticks / node.pacer.rate + 60)])
            deadline = time.monotonic() + 30.0
            while (node._pubs['particles'].get_subscription_count() == 0
                   and time.monotonic() < deadline):
                time.sleep(0.1)
        node.sim.inject(parse_request(MIX % args.n, node.sim.request_defaults()))
        timer = instrument(node, session_module)
        period = 1.0 / node.pacer.rate
        trace = []

        def traced_tick():
            live = node.sim.particles.n
            node._on_tick()
            pacer = node.pacer
            trace.append((pacer.division, pacer.engine_ms[-1] if pacer.engine_ms else 0.0,
                          pacer.steps[-1][0] / live if pacer.steps and live else 0.0,
                          node.sim.t))

        for _ in range(WARM_TICKS):
            traced_tick()
        timer.clear()
        writer = node.session.bag._worker.native_id
        main = threading.get_native_id()
        cpu0 = thread_cpu_s(main), thread_cpu_s(writer)
        ticks, start = [], time.perf_counter()
        due = start
        for _ in range(args.ticks):
            begin = time.perf_counter()
            traced_tick()
            ticks.append(time.perf_counter() - begin)
            due += period
            time.sleep(max(0.0, due - time.perf_counter()))
        wall = time.perf_counter() - start
        cpu1 = thread_cpu_s(main), thread_cpu_s(writer)
        live = node.sim.particles.n
    finally:
        node.close_recorders()
        node.destroy_node()
        rclpy.try_shutdown()
        if subscriber is not None:
            subscriber.kill()
            subscriber.wait()
    per_tick = 1e3 / args.ticks
    tick_ms = 1e3 * np.array(ticks)
    return {'n': args.n, 'live_at_end': live, 'ticks': args.ticks, 'engine': 'running' if args.run
            else 'paused', 'division': node.pacer.division, 'subscriber': args.subscriber,
            'load_average': os.getloadavg()[0],
            'parts_ms_per_tick': {k: v * per_tick for k, v in timer.seconds.most_common()},
            'calls': dict(timer.calls), 'tick_ms_p50': float(np.percentile(tick_ms, 50)),
            'tick_ms_mean': float(tick_ms.mean()),
            'main_thread_cpu_ms_per_tick': (cpu1[0] - cpu0[0]) * per_tick,
            'writer_thread_cpu_ms_per_tick': (cpu1[1] - cpu0[1]) * per_tick,
            'wall_s': wall, 'mcap_mb': mcap.stat().st_size / 1e6,
            'rate': node.pacer.rate, 'trace': trace if args.trace else None}


def print_trace(trace, rate: float) -> None:
    """Each tick (step division, engine ms, steps per particle), the engine's medians over
    ticks 30-90 and 90-, and the achieved real-time factor over the last 2 s."""
    for k, (division, engine, steps, _) in enumerate(trace):
        print(f'  tick {k:3d}: 2^{division}, engine {engine:6.1f} ms, {steps:5.2f} steps each')
    engine = np.array([row[1] for row in trace])
    print(f'  engine ms, medians: ticks 30-90 {np.median(engine[30:90]):.1f}, 90- '
          f'{np.median(engine[90:]):.1f}')
    last = trace[-int(2 * rate):]
    achieved = (last[-1][3] - last[0][3]) / ((len(last) - 1) / rate)
    print(f'  achieved real-time factor over the last {len(last)} ticks: {achieved:.4f}')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--n', type=int, default=20_000, help='particles of the 1-50 um mix')
    parser.add_argument('--ticks', type=int, default=150)
    parser.add_argument('--run', action='store_true', help='advance the engine')
    parser.add_argument('--division', type=int, help="fix the pacer's step division")
    parser.add_argument('--subscriber', action='store_true')
    parser.add_argument('--trace', action='store_true', help='every tick from the release')
    parser.add_argument('--json', action='store_true')
    args = parser.parse_args()
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', str(random.randint(101, 200)))
    result = measure(args)
    if args.json:
        print(json.dumps(result, indent=2))
        return
    print(f"N {result['n']} ({result['live_at_end']} live at the end), {result['ticks']} ticks, "
          f"engine {result['engine']}, division {result['division']}, subscriber "
          f"{result['subscriber']}, load {result['load_average']:.2f}")
    for label, ms in result['parts_ms_per_tick'].items():
        print(f"  {label:52s} {ms:6.2f} ms/tick ({result['calls'][label]} calls)")
    if result['trace']:
        print_trace(result['trace'], result['rate'])
    print(f"  tick p50 {result['tick_ms_p50']:.2f} ms, mean {result['tick_ms_mean']:.2f} ms; "
          f"CPU per tick: main thread {result['main_thread_cpu_ms_per_tick']:.2f} ms, MCAP "
          f"writer thread {result['writer_thread_cpu_ms_per_tick']:.2f} ms")


if __name__ == '__main__':
    main()

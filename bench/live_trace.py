"""Where a node_live trial loses its real-time factor (issue 16): the real ParticleSimNode in this
process, ticked by its own rclpy timer (`rclpy.spin_once`, as `ros2 run` spins it), on
bv_reference.yaml recording MCAP, with a process subscribing to the cloud as bench/node_live.py's
client does (`--markers`: to the markers too). N of the 1-50 um mix are released as in node_live,
and the node runs `--window` s; every tick's step division, advance (ms) and interval to the
next tick are kept, and over the last 2 s (node_live's verdict window) it prints the achieved
real-time factor, the ticks at a divided step, the intervals over 40 ms and each tick.
`--budget` sets the pacer's TICK_BUDGET (`ros.pacing`) in this process, for comparing budgets
on the same machine minutes apart.

    .venv/bin/python bench/live_trace.py [--n 20000] [--window 5] [--budget 0.95] [--markers]
        [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from tick_parts import MIX, REPO, SUBSCRIBER

VERDICT_S = 2.0  # s of wall time the achieved real-time factor is taken over (RTF_WINDOW)


def measure(args) -> dict:
    import rclpy
    from rclpy.parameter import Parameter

    import particle_sim.ros.pacing as pacing
    from particle_sim.engine.request import parse_request
    from particle_sim.ros.node import ParticleSimNode

    if args.budget is not None:
        pacing.TICK_BUDGET = args.budget
    mcap = Path(tempfile.mkdtemp(prefix='live_trace_')) / 'live_trace.mcap'
    rclpy.init(args=['--ros-args', '--params-file',
                     str(REPO / 'msg_configs' / 'bv_reference.yaml')])
    node = ParticleSimNode(parameter_overrides=[
        Parameter('record.mcap', value=str(mcap)), Parameter('max_particles', value=200_000),
        Parameter('max_request_count', value=max(100_000, args.n))])
    subscriber = subprocess.Popen([sys.executable, '-c', SUBSCRIBER, str(args.window + 60)]
                                  + ([] if args.markers else ['cloud']))
    ticks = []
    end = node.pacer.end

    def traced_end(wall: float) -> None:
        end(wall)
        p = node.pacer
        ticks.append((wall, p.division, p.engine_ms[-1] if p.engine_ms else 0.0, node.sim.t))

    node.pacer.end = traced_end

    def spin(seconds: float) -> None:
        until = time.monotonic() + seconds
        while time.monotonic() < until:
            rclpy.spin_once(node, timeout_sec=0.01)

    try:
        node.paused = True
        spin(3.0)  # the subscriber matched
        node.sim.inject(parse_request(MIX % args.n, node.sim.request_defaults()))
        spin(2.0)
        ticks.clear()
        node.paused = False
        spin(args.window)
    finally:
        node.close_recorders()
        node.destroy_node()
        rclpy.try_shutdown()
        subscriber.kill()
        subscriber.wait()
    wall, division, engine, t = (np.array(column) for column in zip(*ticks, strict=True))
    last = wall > wall[-1] - VERDICT_S
    w, tt, d, e = wall[last], t[last], division[last], engine[last]
    nominal = node.sim.scenario['real_time_factor'] / node.pacer.rate
    intervals = np.diff(w)
    return {'n': args.n, 'budget': pacing.TICK_BUDGET, 'load_average': os.getloadavg()[0],
            'rtf_achieved': float((tt[-1] - tt[0]) / (w[-1] - w[0])),
            'progress_ticks': float(np.diff(tt).sum() / nominal), 'ticks': int(len(intervals)),
            'divided_ticks': int((np.diff(tt) < 0.99 * nominal).sum()),
            'wall_s': float(w[-1] - w[0]), 'intervals_over_40_ms': int((intervals > 0.04).sum()),
            'interval_ms_max': float(1e3 * intervals.max()),
            'engine_ms_p50': float(np.median(e)),
            'trace': [(int(a), float(b), float(1e3 * c))
                      for a, b, c in zip(d[1:], e[1:], intervals, strict=True)]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--n', type=int, default=20_000, help='particles of the 1-50 um mix')
    parser.add_argument('--window', type=float, default=5.0, help='s of running')
    parser.add_argument('--budget', type=float, help="the pacer's TICK_BUDGET")
    parser.add_argument('--markers', action='store_true', help='subscribe to the markers too')
    parser.add_argument('--json', action='store_true')
    args = parser.parse_args()
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    os.environ.setdefault('ROS_DOMAIN_ID', str(random.randint(101, 200)))
    r = measure(args)
    if args.json:
        print(json.dumps(r))
        return
    print(f"N {r['n']}, TICK_BUDGET {r['budget']}, load {r['load_average']:.2f}; the last "
          f"{VERDICT_S:g} s: achieved RTF {r['rtf_achieved']:.4f}, progress "
          f"{r['progress_ticks']:.1f} nominal ticks in {r['ticks']} ({r['divided_ticks']} at a "
          f"divided step), {r['wall_s']:.3f} s of wall time, {r['intervals_over_40_ms']} "
          f"intervals over 40 ms (max {r['interval_ms_max']:.1f}), engine p50 "
          f"{r['engine_ms_p50']:.1f} ms")
    print('  each tick: division / engine ms / interval ms')
    print('  ' + ' '.join(f'{d}/{e:.0f}/{i:.0f}' for d, e, i in r['trace']))


if __name__ == '__main__':
    main()

"""Node live capacity (SPEC §7, issue 10): the most BV particles the node keeps live at 30 Hz at
the default slow motion (real_time_factor 0.01) with the engine running.

The node (its own process, bv_reference.yaml, recording MCAP) is paused, given N particles
released over the headwall, and run for `--window` s; it keeps up when the achieved real-time
factor in /diagnostics stays within 10 % of the requested one (the node slows its simulated step
instead of dropping ticks, so falling behind shows there) and the median tick is under the
period. N doubles from `--start` until the node falls behind, then is bisected `--refine` times.

This machine's speed moves up to ~2x within minutes (BENCHMARKS.md). `--calibrate` times, before
each trial, the engine alone in this process on the same N released the same way (150 advances
of the node's step with a pause between them as between the node's ticks; the median ms of
advances 90-150, the trial's verdict window), so a verdict can be read beside the speed the
machine had then.

    .venv/bin/python bench/node_live.py [--diameter 25e-6 | --mix] [--calibrate] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import rclpy
from engine_ab import GAP
from node import REPO, Bench, _node_command
from std_msgs.msg import String
from std_srvs.srv import Trigger

from particle_sim.engine.request import parse_request
from particle_sim.engine.simulation import Simulation
from particle_sim.physics.parameters import scenario
from particle_sim.physics.params_file import read_params_file

RATE, RTF = 30.0, 0.01
MIX = "diameter: {min: 1.0e-6, max: 50.0e-6, distribution: log-uniform}"
# Released over the headwall as in the demo's size spread: a 25 um particle then lives
# 0.11-0.19 s (11-19 s of wall time), so the live count stays near N through a trial.
RELEASE = "position: {r: 0.5, theta: 0.0, z: 0.001}, spread: {r: 0.8, theta: 6.283, z: 0.0}"


def engine_alone(n: int, size: str) -> float:
    """The median ms of advances 90-150 of the engine alone (module docstring), on
    bv_reference.yaml as the node."""
    params = read_params_file(REPO / 'msg_configs' / 'bv_reference.yaml')
    params.update(max_particles=200_000, max_request_count=max(100_000, n))  # as the node's
    sim = Simulation(scenario(params))
    request = f'{{count: {n}, {RELEASE}, {size}, label: live}}'
    sim.inject(parse_request(request, sim.request_defaults()))
    ms = []
    for _ in range(150):
        time.sleep(GAP)
        start = time.perf_counter()
        sim.advance(RTF / RATE)
        ms.append(1e3 * (time.perf_counter() - start))
    return float(np.median(ms[90:]))


def trial(b: Bench, clear, n: int, size: str, window: float,
          calibrate: bool) -> dict[str, float]:
    b.set_paused(True)
    future = clear.call_async(Trigger.Request())
    assert b.spin_until(future.done, 10.0)
    alone = engine_alone(n, size) if calibrate else float('nan')
    b.inject.publish(String(data=f'{{count: {n}, {RELEASE}, {size}, label: live}}'))
    assert b.spin_until(lambda: b.width >= n, 60.0), 'particles did not appear'
    b.set_paused(False)
    d = b.fresh_diagnostics(window)
    return {'n': n, 'live_at_end': int(d['live_particles']),
            'rtf_achieved': float(d['real_time_factor_achieved']),
            'tick_ms_p50': float(d['tick_ms_p50']), 'tick_ms_p99': float(d['tick_ms_p99']),
            'tick_interval_ms_p99': float(d['tick_interval_ms_p99']),
            'steps_per_tick': float(d['steps_per_tick']),
            'engine_ms_p50': float(d['engine_ms_p50']),
            'engine_budget_ms': float(d['engine_budget_ms']),
            'step_division': int(d['step_division']), 'engine_alone_ms': alone}


def keeps_up(r: dict[str, float]) -> bool:
    """The achieved real-time factor within 10 % and the median tick within the period (the
    p99 is reported, not judged: on a shared 2-core machine it measures the neighbours)."""
    return r['rtf_achieved'] >= 0.9 * RTF and r['tick_ms_p50'] < 1e3 / RATE


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--diameter', type=float, default=25e-6, help='particle diameter, m')
    parser.add_argument('--mix', action='store_true', help='log-uniform 1-50 um instead')
    parser.add_argument('--start', type=int, default=500)
    parser.add_argument('--window', type=float, default=5.0, help='s of running per trial')
    parser.add_argument('--refine', type=int, default=3)
    parser.add_argument('--calibrate', action='store_true',
                        help="time the engine alone before each trial (the machine's speed)")
    parser.add_argument('--json', action='store_true')
    args = parser.parse_args()
    size = MIX if args.mix else f'diameter: {args.diameter!r}'
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                      ROS_DOMAIN_ID=str(random.randint(101, 200)))
    mcap = Path(tempfile.mkdtemp(prefix='particle_sim_live_')) / 'live.mcap'
    node_args = argparse.Namespace(rate=RATE, rtf=RTF, n=200_000, no_record=False, set=[])
    proc = subprocess.Popen(_node_command(node_args, mcap), stdout=subprocess.DEVNULL)
    rclpy.init()
    trials = []
    try:
        b = Bench()
        clear = b.node.create_client(Trigger, '/particle_sim/clear')
        assert clear.wait_for_service(timeout_sec=300.0)
        good, bad, n = 0, 0, args.start
        while not bad:
            trials.append(trial(b, clear, n, size, args.window, args.calibrate))
            good, bad, n = (n, 0, 2 * n) if keeps_up(trials[-1]) else (good, n, n)
        for _ in range(args.refine):
            n = (good + bad) // 2
            trials.append(trial(b, clear, n, size, args.window, args.calibrate))
            good, bad = (n, bad) if keeps_up(trials[-1]) else (good, n)
        b.node.destroy_node()
    finally:
        rclpy.try_shutdown()
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
    result = {'particles': 'log-uniform 1-50 um' if args.mix else f'{args.diameter * 1e6:g} um',
              'rate_hz': RATE, 'real_time_factor': RTF, 'most_kept_live': good,
              'first_falling_behind': bad, 'trials': trials}
    if args.json:
        print(json.dumps(result, indent=2))
        return
    for r in trials:
        alone = f", engine alone {r['engine_alone_ms']:.1f} ms" if args.calibrate else ''
        print(f"N {r['n']:6d}: achieved RTF {r['rtf_achieved']:.4f}, tick p50 "
              f"{r['tick_ms_p50']:.1f} ms, p99 {r['tick_ms_p99']:.1f} ms, interval p99 "
              f"{r['tick_interval_ms_p99']:.1f} ms, "
              f"{r['steps_per_tick']:.0f} steps/tick, engine p50 {r['engine_ms_p50']:.1f} ms "
              f"(budget {r['engine_budget_ms']:.1f}), step / 2^{r['step_division']}, "
              f"{r['live_at_end']} live at the end{alone} "
              f"-> {'keeps up' if keeps_up(r) else 'falls behind'}")
    print(f"{result['particles']}: the node keeps {good} live at {RATE:g} Hz, RTF {RTF} "
          f"(falls behind at {bad})")


if __name__ == '__main__':
    main()

"""`particle-sim demo` (what `make run` runs): the node on the thesis's BV case
(`msg_configs/bv_thesis.yaml`: SRM gas, drag only, wall at r/a = 0.99, the scenario that
reproduces the thesis), the Fig. 5-4 particles and a 1-50 um spread injected over ROS, a summary
that checks Fig. 5-4's outcome (50 um reach the wall, 1 um exit), and the recordings of the run.

The node runs as its own process, as `ros2 run` starts it, on localhost discovery and a random
ROS_DOMAIN_ID (so it neither meets nor disturbs other graphs), at the file's real-time factor
(0.01: the Fig. 5-4 particles end within 0.2 s of simulated time, 20 s on screen). A new wave of
the size spread is injected every `--wave-period` simulated seconds, so the chamber is never
empty while the demo runs; it stops at `--max-sim-time` (near-critical sizes spiral for up to
~2 s and are reported as still live) or when every particle has ended.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import shutil
import signal
import subprocess
import sys
import time
from collections import Counter
from datetime import datetime
from pathlib import Path

import yaml

from ..engine.confinement import describe
from .inject_cmd import publish_requests

REPO = Path(__file__).resolve().parents[2]
PARAMS = 'bv_thesis.yaml'
NODE = 'particle_sim'
TERMINAL = ('wall_impact', 'headwall', 'exit', 'invalid')
WAVE_REQUEST = 'size_spread.yaml'  # re-injected, relabelled, every wave period
THESIS_FIG_5_4 = {1e-6: 'exit', 50e-6: 'wall_impact'}  # the outcome the thesis's figure shows
# Last resort only: the demo waits for the node while its process lives (a first start
# compiles the tracer: 27 s on the quiet 2-core machine, ~75 s loaded; 3x slower still fits).
START_TIMEOUT = 600.0
WAIT_REPORT_S = 10.0  # a "still waiting" line this often


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        'demo', help="run the node on the thesis's BV case with the Fig. 5-4 particles",
        description=f'Start the node on msg_configs/{PARAMS} (SRM gas, drag only, wall at '
        'r/a = 0.99), inject the thesis Fig. 5-4 particles (1, 25, 50 um from r/a = 0.1, 0.5, '
        '0.9) and waves of a log-uniform 1-50 um spread, and record the run to MCAP and Rerun.')
    p.add_argument('--real-time-factor', type=float, default=None,
                   help='simulated seconds per wall second (default: the file\'s, 0.01)')
    p.add_argument('--max-sim-time', type=float, default=0.25, metavar='S',
                   help='stop this much simulated time after the first injection '
                   '(default 0.25 s)')
    p.add_argument('--wave-period', type=float, default=0.05, metavar='S',
                   help='inject another size spread every S simulated seconds, up to one '
                   'period before the end (default 0.05 s; 0 = once)')
    p.add_argument('--timeout', type=float, default=120.0, metavar='S',
                   help='stop after this much wall time once the node is up (default 120 s)')
    p.add_argument('--start-timeout', type=float, default=START_TIMEOUT, metavar='S',
                   help='give up if the node is not up after this much wall time (default '
                   f'{START_TIMEOUT:.0f} s; a first start compiles the tracer, ~30-75 s on 2 '
                   'cores, unless `make setup` did)')
    p.add_argument('--out', type=Path, default=Path('runs'),
                   help='directory for runs/<timestamp>/ (default runs)')
    p.add_argument('--no-record', action='store_true', help='do not write MCAP/Rerun files')
    p.set_defaults(func=run)


def config_path(*parts: str) -> Path:
    """A file of msg_configs/: from the source tree, else from the installed package share."""
    local = REPO.joinpath('msg_configs', *parts)
    if local.exists():
        return local
    from ament_index_python.packages import get_package_share_directory

    return Path(get_package_share_directory('particle_sim'), 'msg_configs', *parts)


def node_command() -> list[str]:
    """The node executable as `ros2 run particle_sim particle_sim_node` finds it (the ament
    index), else the console script installed beside this Python."""
    try:
        from ament_index_python.packages import get_package_prefix

        exe = Path(get_package_prefix('particle_sim'), 'lib', 'particle_sim', 'particle_sim_node')
        if exe.exists():
            return [str(exe)]
    except (LookupError, OSError, ValueError):
        pass
    return [str(Path(sys.executable).with_name('particle_sim_node'))]


class _Watcher:
    """Collects the node's events and simulation time."""

    def __init__(self, node) -> None:
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import String

        self.injected = 0
        self.answered = 0  # requests answered by an injected or rejected event
        self.outcomes: Counter[str] = Counter()
        self.rejected: list[dict] = []
        self.fig: list[dict] = []
        self.t = 0.0
        self.t_first: float | None = None  # simulation time of the first injection, s
        self.events_received = 0
        self.t_stop: float | None = None  # once set, later events are not the demo's
        node.create_subscription(String, f'/{NODE}/events', self.on_event, 1000)
        self.clock = node.create_subscription(Clock, '/clock', self.on_clock, 10)

    def on_event(self, msg) -> None:
        event = json.loads(msg.data)
        if self.t_stop is not None and event.get('t', 0.0) > self.t_stop:
            return
        self.events_received += 1
        kind = event['type']
        if kind in ('injected', 'rejected'):
            self.answered += 1
        if kind == 'injected':
            self.injected += event['count']
            if self.t_first is None:
                self.t_first = event['t']
        elif kind == 'rejected':
            self.rejected.append(event)
        elif kind in TERMINAL:
            self.outcomes[kind] += 1
            if event['label'].startswith('fig5-4'):
                self.fig.append(event)

    def on_clock(self, msg) -> None:
        self.t = msg.clock.sec + 1e-9 * msg.clock.nanosec

    @property
    def done(self) -> int:
        return sum(self.outcomes.values())

    @property
    def elapsed(self) -> float:
        """Simulated time since the first injection, s."""
        return 0.0 if self.t_first is None else self.t - self.t_first


def _stop(proc: subprocess.Popen) -> None:
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def run(args: argparse.Namespace) -> int:
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    domain = random.randint(1, 100)
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(domain))
    params_file = config_path(PARAMS)
    ros_args = ['--ros-args', '--params-file', str(params_file)]
    rtf = yaml.safe_load(params_file.read_text())[NODE]['ros__parameters']['real_time_factor']
    if args.real_time_factor is not None:
        rtf = float(args.real_time_factor)
        ros_args += ['-p', f'real_time_factor:={rtf!r}']
    run_dir = None
    if not args.no_record:
        run_dir = (args.out / datetime.now().strftime('%Y%m%d-%H%M%S')).resolve()
        run_dir.mkdir(parents=True, exist_ok=True)
        ros_args += ['-p', f'record.mcap:={run_dir / "run.mcap"}',
                     '-p', f'record.rrd:={run_dir / "run.rrd"}']
    print(f'starting the node on {params_file} (ROS_DOMAIN_ID={domain}, localhost only, '
          f'real-time factor {rtf})', flush=True)
    proc = subprocess.Popen(node_command() + ros_args)
    rclpy.init()
    up = False
    try:
        node = rclpy.create_node('particle_sim_demo', start_parameter_services=False)
        watcher = _Watcher(node)
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        publisher = node.create_publisher(String, f'/{NODE}/inject', qos)
        up = _wait_for_node(node, publisher, proc, args.start_timeout)
        if not up:
            return 1
        requests = sorted(config_path('demo_requests').glob('*.yaml'))
        publish_requests(node, publisher, [p.read_text() for p in requests], wait=5.0)
        print('injected ' + ', '.join(p.name for p in requests))
        sent = len(requests)
        waves, done_waves = _waves(args.wave_period, args.max_sim_time), 0
        deadline = time.monotonic() + args.timeout
        while proc.poll() is None and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
            if (done_waves < len(waves) and watcher.t_first is not None
                    and watcher.elapsed >= waves[done_waves]):
                done_waves += 1
                publish_requests(node, publisher, [_wave_request(done_waves)], wait=5.0)
                sent += 1
            if watcher.answered == sent and (
                    watcher.done >= watcher.injected and done_waves == len(waves)
                    or watcher.elapsed >= args.max_sim_time):
                break
        _drain(node, watcher)
        node.destroy_node()
    except KeyboardInterrupt:
        print('interrupted' + (f': the recording so far is in {run_dir}' if up and run_dir
                               else ''), file=sys.stderr)
        return 130
    finally:
        rclpy.try_shutdown()
        _stop(proc)
        if not up and run_dir is not None:
            shutil.rmtree(run_dir, ignore_errors=True)  # nothing ran: no empty recording
    _summary(watcher, params_file, run_dir)
    return 0 if proc.returncode == 0 else 1


def _wait_for_node(node, publisher, proc: subprocess.Popen, limit: float) -> bool:
    """Spin until the node listens on `~/inject`, saying every WAIT_REPORT_S that it is still
    waiting; False, with what to do, if the node process ended or `limit` s passed."""
    import rclpy

    start = time.monotonic()
    next_report = start + WAIT_REPORT_S
    while publisher.get_subscription_count() == 0:
        now = time.monotonic()
        if proc.poll() is not None:
            print(f'the node exited (status {proc.returncode}) before it came up: see its log '
                  'above', file=sys.stderr)
            return False
        if now - start > limit:
            print(f'the node did not come up within {limit:.0f} s: see its log above; run '
                  '`make setup` (it compiles the tracer ahead), or start the node by hand '
                  '(`.venv/bin/particle_sim_node`) to see what it does, or give it longer '
                  '(`particle-sim demo --start-timeout S`)', file=sys.stderr)
            return False
        if now >= next_report:
            next_report = now + WAIT_REPORT_S
            print(f'waiting for the node: {now - start:.0f} s (its first start compiles the '
                  'tracer)', flush=True)
        rclpy.spin_once(node, timeout_sec=0.1)
    print(f'the node is up after {time.monotonic() - start:.1f} s', flush=True)
    return True


def _drain(node, watcher: _Watcher, quiet: float = 0.3, limit: float = 5.0) -> None:
    """Take the events already delivered before stopping: spin_once runs one callback at a
    time, so a /clock past the end can be taken while older events still wait in their
    queue. The clock is no longer followed and events after the stop's simulation time are
    left out (the summary is of the run up to the stop); returns once no event arrived for
    `quiet` s (at most `limit` s)."""
    import rclpy

    node.destroy_subscription(watcher.clock)
    watcher.t_stop = watcher.t
    deadline, last, seen = time.monotonic() + limit, time.monotonic(), watcher.events_received
    while time.monotonic() < deadline and time.monotonic() - last < quiet:
        rclpy.spin_once(node, timeout_sec=0.02)
        if watcher.events_received != seen:
            seen, last = watcher.events_received, time.monotonic()


def _waves(period: float, end: float) -> list[float]:
    """Simulated times after the first injection at which another size spread goes in."""
    if period <= 0:
        return []
    return [k * period for k in range(1, math.ceil(end / period)) if k * period <= end - period]


def _wave_request(wave: int) -> str:
    request = yaml.safe_load(config_path('demo_requests', WAVE_REQUEST).read_text())
    request['label'] = f'{request["label"]} wave {wave}'
    return json.dumps(request)


def _fig_5_4_verdict(fig: list[dict]) -> str:
    """Whether the Fig. 5-4 sizes the thesis draws with a clear fate end as it shows."""
    lines = []
    for diameter, fate in THESIS_FIG_5_4.items():
        rows = [e for e in fig if math.isclose(e['diameter'], diameter)]
        ok = len(rows) == 3 and all(e['type'] == fate for e in rows)
        lines.append(f'{1e6 * diameter:.0f} um: {", ".join(e["type"] for e in rows) or "none"}'
                     f' ({"as" if ok else "NOT as"} the thesis: {fate} from every start)')
    return '; '.join(lines)


def _summary(w: _Watcher, params_file: Path, run_dir: Path | None) -> None:
    exits, wall = w.outcomes['exit'], w.outcomes['wall_impact']
    print(f'\nscenario {params_file}: simulated {w.elapsed:.4f} s after the first injection')
    print(f'injected {w.injected}, wall impacts {wall}, exits {exits}, headwall '
          f'{w.outcomes["headwall"]}, still live {w.injected - w.done}'
          + (f', rejected requests {len(w.rejected)}' if w.rejected else ''))
    print(describe(w.outcomes))
    if w.fig:
        print('\nFig. 5-4 particles:  label             D (um)  outcome       t (s)   r/a    z/a')
        for e in sorted(w.fig, key=lambda e: (e['label'], e['diameter'])):
            print(f'{"":20} {e["label"]:17} {1e6 * e["diameter"]:6.1f}  {e["type"]:12} '
                  f'{e["t"]:7.4f} {e["r_over_a"]:6.3f} {e["z_over_a"]:6.3f}')
        print(f'Fig. 5-4 check: {_fig_5_4_verdict(w.fig)}')
    if run_dir is not None:
        print(f'\nrecordings in {run_dir}:')
        for name in ('run.rrd', 'run.mcap'):
            path = run_dir / name
            if path.exists():
                print(f'  rerun {path}')

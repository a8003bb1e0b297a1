"""`particle-sim replay BAG`: a recorded run's bag as a Rerun view, on ROS topics, or re-run.

Actions (any combination; none: print a summary of the bag):

- `--rrd OUT`: our Rerun view of the bag (`recording.rerun_recorder.mcap_to_rrd`).
- `--spawn`: open it in the Rerun viewer (the `--rrd` file, or one in a temporary directory,
  which is kept: the viewer reads it after this command returns). The viewer is the `rerun` next
  to this Python, else on PATH; `PARTICLE_SIM_RERUN` names another executable.
- `--ros [--rate X]`: republish every message on its topic at the recorded pace / X.
- `--resimulate [--tolerance M]`: re-run the engine from the bag's parameters and requests and
  compare with the recorded particles; exit 1 if a frame deviates by more than M metres
  (default 0: equal at float32).

Exit status: 0 done, 1 a re-simulation mismatch, 2 a bag that cannot be read or used.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

PARTICLES_TOPIC = '/particle_sim/particles'
VIEWER_ENV = 'PARTICLE_SIM_RERUN'
MAX_LISTED_MISMATCHES = 5


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        'replay', help='replay a recorded bag (Rerun, ROS topics, re-simulation)',
        description='Replay a run\'s MCAP bag. With no action, print its summary.')
    p.add_argument('bag', type=Path, help='MCAP bag of a run (particle-sim run --mcap, or the '
                   'node with record.mcap)')
    p.add_argument('--rrd', type=Path, metavar='OUT', help='write our Rerun view to OUT')
    p.add_argument('--spawn', action='store_true', help='open the Rerun view in the viewer')
    p.add_argument('--ros', action='store_true',
                   help='republish every recorded message on its ROS topic at the recorded pace')
    p.add_argument('--rate', type=float, default=1.0, metavar='X',
                   help='with --ros: playback speed factor (default 1)')
    p.add_argument('--wait', type=float, default=2.0, metavar='S',
                   help='with --ros: seconds to wait for a subscriber of the particles topic '
                        'before starting (default 2)')
    p.add_argument('--resimulate', action='store_true',
                   help='re-run the engine from the bag and compare with the recorded particles')
    p.add_argument('--tolerance', type=float, default=0.0, metavar='M',
                   help='with --resimulate: largest position deviation accepted, m (default 0: '
                        'equal at float32)')
    p.set_defaults(func=run)


def _error(message: str) -> int:
    print(f'particle-sim replay: error: {message}', file=sys.stderr)
    return 2


def _print_summary(bag: Path, channels) -> None:
    from ..recording.mcap_reader import read_metadata
    from ..recording.replay import summarise

    summary = summarise(bag, channels)
    span = summary.span_ns
    duration = (span[1] - span[0]) * 1e-9 if span else 0.0
    print(f'{bag}: {summary.messages} messages, {duration:.3f} s of log time'
          + ('' if summary.complete else ' (cut off: no summary, read up to the last chunk)'))
    width = max((len(t) for t in summary.channels), default=5)
    for topic in sorted(summary.channels):
        c = summary.channels[topic]
        print(f'  {topic:<{width}}  {c.type_name:<32} {c.count:>7} msgs  {c.nbytes / 1e6:9.3f} MB')
    params = read_metadata(bag).get('particle_sim.parameters')
    if params:
        print('parameters:')
        for name in sorted(params):
            print(f'  {name}: {params[name]}')
    else:
        print('parameters: none recorded (no particle_sim.parameters metadata)')


def _viewer() -> str:
    chosen = os.environ.get(VIEWER_ENV)
    if chosen:
        return chosen
    beside = Path(sys.executable).with_name('rerun')
    return str(beside) if beside.exists() else (shutil.which('rerun') or 'rerun')


def _resimulate(bag: Path, tolerance: float) -> int:
    from ..recording.resimulate import ResimulationError, resimulate

    try:
        report = resimulate(bag, tolerance)
    except ResimulationError as exc:
        return _error(f'{bag}: cannot re-simulate: {exc}')
    verdict = 'reproduced' if report.ok else 'MISMATCH'
    print(f'resimulate: {verdict}: {report.frames} frames, {report.points} points, '
          f'{report.requests} requests ({report.rejected} refused); max position deviation '
          f'{report.max_deviation:.3g} m (tolerance {tolerance:g} m, float32)')
    for m in report.mismatches[:MAX_LISTED_MISMATCHES]:
        print(f'  t = {m.t:.9f} s: {m.reason}')
    if len(report.mismatches) > MAX_LISTED_MISMATCHES:
        print(f'  ... {len(report.mismatches) - MAX_LISTED_MISMATCHES} more frames differ')
    return 0 if report.ok else 1


def run(args: argparse.Namespace) -> int:
    from ..recording.replay import BagError, check_bag

    if not args.rate > 0:
        return _error(f'--rate must be > 0, got {args.rate}')
    if not args.tolerance >= 0:
        return _error(f'--tolerance must be >= 0, got {args.tolerance}')
    try:
        channels = check_bag(args.bag, PARTICLES_TOPIC)
    except BagError as exc:
        return _error(str(exc))
    if not (args.rrd or args.spawn or args.ros or args.resimulate):
        _print_summary(args.bag, channels)
        return 0
    status = 0
    if args.rrd or args.spawn:
        from ..recording.rerun_recorder import mcap_to_rrd

        rrd = args.rrd or Path(tempfile.mkdtemp(prefix='particle_sim_replay_'),
                               args.bag.with_suffix('.rrd').name)
        try:
            frames = mcap_to_rrd(args.bag, rrd)
        except (ValueError, OSError) as exc:
            return _error(f'{args.bag}: {exc}')
        print(f'rrd: {rrd} ({frames} particle frames)')
        if args.spawn:
            command = [_viewer(), str(rrd)]
            try:
                subprocess.Popen(command, start_new_session=True)
            except OSError as exc:
                return _error(f'cannot start the viewer {command[0]!r}: {exc.strerror or exc}')
            print(f'viewer: {json.dumps(command)}')
    if args.ros:
        from ..recording.replay import republish

        sent = republish(args.bag, channels, rate=args.rate, wait_for=PARTICLES_TOPIC,
                         wait_s=args.wait)
        print(f'ros: republished {sent} messages at rate x{args.rate:g}')
    if args.resimulate:
        status = _resimulate(args.bag, args.tolerance)
    return status

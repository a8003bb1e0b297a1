"""`particle-sim sweep SWEEP.yaml --out DIR`: a parametric study on Dask distributed (SPEC §6).

Writes `DIR/fates/` (Parquet, one row per particle fate) and `DIR/summary.csv` (one row per grid
point); docs/SWEEPS.md. Exit status 0 when every point is done, 1 when a task failed (the others
complete), 2 for a bad sweep file or option (nothing runs), 130 on Ctrl-C (resume with --resume).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_cluster_arguments(p: argparse.ArgumentParser) -> None:
    """The options `sweep` and `threshold` share: where the tasks run, and the grid limit."""
    from ..sweeps.cluster import CONNECT_TIMEOUT
    from ..sweeps.spec import MAX_POINTS

    p.add_argument('sweep', type=Path, metavar='SWEEP.yaml', help='the sweep file (SPEC §6)')
    p.add_argument('--out', type=Path, required=True, metavar='DIR', help='output directory')
    where = p.add_mutually_exclusive_group()
    where.add_argument('--scheduler', metavar='ADDRESS',
                       help='a running Dask scheduler (tcp://host:8786); default: a local '
                            'cluster')
    where.add_argument('--workers', type=int, metavar='N',
                       help='worker processes of the local cluster (default: the cores)')
    p.add_argument('--timeout', type=float, default=CONNECT_TIMEOUT, metavar='S',
                   help=f'seconds to reach the scheduler (default {CONNECT_TIMEOUT:g})')
    p.add_argument('--yes', action='store_true',
                   help=f'run a grid of more than {MAX_POINTS} points')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        'sweep', help='a parametric sweep on Dask distributed (fates as Parquet, summary CSV)',
        description='Run every grid point of a sweep file on a local Dask cluster or a '
                    'scheduler: DIR/fates/ (Parquet) and DIR/summary.csv.')
    add_cluster_arguments(p)
    p.add_argument('--resume', action='store_true',
                   help='continue the sweep already in DIR, skipping finished points')
    p.set_defaults(func=run)


def open_sweep(args: argparse.Namespace, command: str):
    """The validated sweep and a Dask client context, or None after printing the error."""
    from ..sweeps.cluster import dask_client
    from ..sweeps.spec import SweepError, load_sweep

    if args.workers is not None and args.workers < 1:
        print(f'particle-sim {command}: error: --workers: must be >= 1', file=sys.stderr)
        return None
    try:
        sweep = load_sweep(args.sweep, yes=args.yes)
        return sweep, dask_client(args.scheduler, args.workers, args.timeout)
    except SweepError as exc:
        print(f'particle-sim {command}: error: {exc}', file=sys.stderr)
        return None


def run(args: argparse.Namespace) -> int:
    from ..sweeps import runner
    from ..sweeps.spec import SweepError

    opened = open_sweep(args, 'sweep')
    if opened is None:
        return 2
    sweep, client_context = opened
    try:
        with client_context as client:
            result = runner.run(sweep, args.out, client, resume=args.resume,
                                progress=not args.no_progress)
    except SweepError as exc:
        print(f'particle-sim sweep: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f'particle-sim sweep: interrupted; continue with --resume --out {args.out}',
              file=sys.stderr)
        return 130
    done = len(result.complete)
    print(f'{done} of {len(sweep.points)} points done ({result.skipped} tasks already written): '
          f'{args.out / "fates"}, {args.out / "summary.csv"}')
    for point, reason in sorted(result.failed.items()):
        print(f'particle-sim sweep: {sweep.points[point].describe()} failed: {reason}',
              file=sys.stderr)
    return 1 if result.failed else 0

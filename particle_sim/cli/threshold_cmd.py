"""`particle-sim threshold SWEEP.yaml --out DIR`: the critical diameter of every grid point.

Bisection between the sweep file's threshold.min and threshold.max to threshold.precision (m),
each a chain of Dask tasks; writes `DIR/thresholds.csv` and `DIR/thresholds.png`. Exit status 0
when every point has a clean answer, 1 when a point's bracket holds none, its fate is not
monotone in the diameter, or its tasks failed (each reported), 2 for a bad file or option.
"""

from __future__ import annotations

import argparse
import sys

from .sweep_cmd import add_cluster_arguments, open_sweep


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        'threshold', help='the smallest diameter reaching the wall, per grid point (Dask)',
        description='Bisect the critical diameter (smallest particle reaching the wall) of '
                    'every grid point of a sweep file: DIR/thresholds.csv and a plot.')
    add_cluster_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..sweeps import threshold
    from ..sweeps.spec import SweepError

    opened = open_sweep(args, 'threshold')
    if opened is None:
        return 2
    sweep, client_context = opened
    try:
        sweep.require_threshold()
        with client_context as client:
            results = threshold.run(sweep, args.out, client, progress=not args.no_progress)
    except SweepError as exc:
        print(f'particle-sim threshold: error: {exc}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    bad = 0
    for point, r in zip(sweep.points, results, strict=True):
        problem = r.problem()
        if problem:
            bad += 1
            print(f'particle-sim threshold: {point.describe()}: {problem}', file=sys.stderr)
        else:
            b = r.state.bracket
            print(f'{point.describe()}: critical diameter {b.upper * 1e6:.2f} um '
                  f'(bracket {b.lower * 1e6:.3f}..{b.upper * 1e6:.3f} um, '
                  f'{b.evaluations} evaluations)')
    print(f'{args.out / "thresholds.csv"}, {args.out / "thresholds.png"}')
    return 1 if bad else 0

"""`particle-sim study NAME [--out DIR]`: reproduce a thesis figure (PNG + CSV), or all of them."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register the `study` subcommand on an argparse subparsers object."""
    from ..studies.registry import STUDIES
    p = subparsers.add_parser(
        'study', help='reproduce a thesis figure headlessly (PNG plot and CSV data)',
        description='Reproduce a thesis figure: writes NAME.png and NAME.csv into --out. '
                    f'NAME: all, {", ".join(STUDIES)}.')
    p.add_argument('name', help='figure name (e.g. fig5_5) or "all"')
    p.add_argument('--out', type=Path, default=Path('docs/figures'),
                   help='output directory (default: docs/figures)')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    p.add_argument('--jobs', type=int, default=None,
                   help='worker processes for "all" (default: one per core; 1: none)')
    p.add_argument('--summary', type=Path, help='also write the studies\' key numbers as JSON')
    p.set_defaults(func=handle, handler=handle)
    return p


def handle(args: argparse.Namespace) -> int:
    """Run the study; 0 on success, 2 for an unknown name."""
    from ..studies.registry import run
    t0 = time.perf_counter()
    try:
        results = run(args.name, args.out, progress=not args.no_progress, jobs=args.jobs)
    except (KeyError, ValueError) as exc:
        print(exc.args[0], file=sys.stderr)
        return 2
    if args.summary:
        args.summary.write_text(json.dumps(results, indent=1, default=str))
    print(f'{len(results)} figure(s) written to {args.out} in {time.perf_counter() - t0:.1f} s')
    return 0

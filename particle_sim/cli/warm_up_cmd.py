"""`particle-sim warm-up`: compile the tracer's kernels into numba's on-disk cache now (`make
setup` runs it), so that the first `particle-sim run`, `make run` or `ros2 run` of these sources
loads them in a second instead of compiling them (kernel_cache: the cache is shared by every copy
of the package run by this Python, a colcon install's too)."""

from __future__ import annotations

import argparse
import time


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        'warm-up', help="compile the tracer into numba's cache (make setup runs it)",
        description="Compile the tracer's numba kernels for both chambers into the on-disk "
        'cache, or check that they are there; a no-op in a second when they are.')
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..engine.warm_up import warm_up
    from ..kernel_cache import cache_dir, compile_notice

    def announce(estimate: float) -> None:
        print(f'compiling the tracer into {where} (once per version of the engine sources, '
              f'~{estimate:.0f} s)', flush=True)

    where = cache_dir() or "numba's default cache"
    start = time.monotonic()
    with compile_notice(announce) as compiled:
        warm_up()
    took = time.monotonic() - start
    if 'seconds' in compiled:
        print(f'tracer compiled in {took:.1f} s')
    else:
        print(f'tracer already compiled ({where}): loaded in {took:.1f} s')
    return 0

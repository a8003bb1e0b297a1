"""Run a command beside CPU-bound processes: how the suite fares on a busy machine (issue 17).

    .venv/bin/python bench/cpu_load.py [--procs 2] -- make test

Starts `--procs` processes that spin in pure Python for as long as the command runs, runs the
command, stops them, and prints the command's exit status, its wall time and the 1-minute load
average sampled every `--every` s (min / median / max). Exits with the command's status.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import statistics
import subprocess
import sys
import threading
import time


def _spin() -> None:
    x = 0
    while True:
        x = (x * 1103515245 + 12345) & 0xFFFFFFFF


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--procs', type=int, default=2, help='CPU-bound processes (default 2)')
    parser.add_argument('--every', type=float, default=15.0, help='load sampling period, s')
    parser.add_argument('command', nargs=argparse.REMAINDER, help='-- COMMAND ...')
    args = parser.parse_args()
    command = args.command[1:] if args.command[:1] == ['--'] else args.command
    if not command:
        parser.error('no command given (put it after --)')
    spinners = [mp.Process(target=_spin, daemon=True) for _ in range(args.procs)]
    for p in spinners:
        p.start()
    loads: list[float] = []
    done = threading.Event()

    def sample() -> None:
        while not done.wait(args.every):
            loads.append(os.getloadavg()[0])

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    start = time.monotonic()
    try:
        status = subprocess.call(command)
    finally:
        wall = time.monotonic() - start
        done.set()
        for p in spinners:
            p.terminate()
            p.join()
    loads = loads or [os.getloadavg()[0]]
    print(f'\ncpu_load: `{" ".join(command)}` beside {args.procs} CPU-bound processes: exit '
          f'{status}, wall {wall:.0f} s ({wall / 60:.1f} min); 1-min load average min '
          f'{min(loads):.2f} / median {statistics.median(loads):.2f} / max {max(loads):.2f} '
          f'({len(loads)} samples)', flush=True)
    return status


if __name__ == '__main__':
    sys.exit(main())

"""Two versions of the engine, their ticks interleaved (issue 16): the one way found to compare
engines on this shared machine, whose speed moves up to ~1.7x between runs a minute apart
(BENCHMARKS.md). Each version runs in its own process: a git revision's `particle_sim` exported
into a temporary directory that leads the base's `PYTHONPATH`, the working tree's as installed.
Both get the same particles (the 1-50 um mix released as in bench/node_live.py,
bv_reference.yaml), and each tick advances one engine and then the other by 1/3 ms of simulated
time (30 Hz at real-time factor 0.01), with a pause before each advance as between the node's
ticks; one process waits while the other advances. Both must take the same steps (checked every
tick), unless `--steps-may-differ` (a change that moves the results by round-off, which in time
moves a step count): then each window also gives both engines' accepted steps and the ratio of
their ms per step. Prints the median ms a tick of each and the median of the per-tick ratios,
over windows of the particles' age.

    .venv/bin/python bench/engine_ab.py --base REV [--n 20000] [--ticks 150] [--threads 2]
        [--steps-may-differ] [--json]

numba compiles the base's kernels on first use (into the same cache, by their sources). Until
2026-12-18 both versions ran in one process, the base as a package `particle_sim_base`; there a
kernel of the working tree could call the base's compiled function of the same name where that
function is compiled on its own rather than inlined (the working tree's `gas_velocity` read its
profile table through the base's `table_values`: 0.73 off the exact gas velocity, against 3.6e-13
alone), so comparisons made that way are sound only where the two versions' non-inlined kernel
functions are the same (BENCHMARKS.md).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numba
import numpy as np
from tick_parts import MIX  # the mix released as in bench/node_live.py

# in a worker process, the version its PYTHONPATH leads with
from particle_sim.engine.request import parse_request
from particle_sim.engine.simulation import Simulation
from particle_sim.physics.parameters import scenario
from particle_sim.physics.params_file import read_params_file

REPO = Path(__file__).resolve().parents[1]
TICK = 0.01 / 30.0  # s of simulated time a tick
GAP = 0.012  # s of pause before each advance (the node's engine waits for its next tick)
WINDOWS = ((0, 30), (30, 90), (90, 150))


def export_base(rev: str, into: Path) -> None:
    """`particle_sim` of git revision `rev` under `into`."""
    done = subprocess.run(['git', '-C', str(REPO), 'archive', '--format=tar', rev,
                           'particle_sim'], capture_output=True)
    if done.returncode:
        raise SystemExit(f'cannot export particle_sim at {rev!r}: '
                         f'{done.stderr.decode().strip()}')
    with tarfile.open(fileobj=io.BytesIO(done.stdout)) as tar:
        tar.extractall(into, filter='data')


def simulation(n: int) -> Simulation:
    """A Simulation with n particles of the mix, on bv_reference.yaml."""
    sim = Simulation(scenario(read_params_file(REPO / 'msg_configs' / 'bv_reference.yaml')))
    sim.inject(parse_request(MIX % n, sim.request_defaults()))
    return sim


def worker(n: int, threads: int) -> None:
    """A version's process (`--worker`): its Simulation of n of the mix; on each line read, one
    advance of TICK, answered with its ms and accepted steps."""
    numba.set_num_threads(threads)
    try:
        sim = simulation(n)
        sim.warm_up()
    except Exception as exc:  # an older engine: another parameter set, another API
        print(f'error {type(exc).__name__}: {exc}', flush=True)
        return
    print('ready', flush=True)
    for _ in sys.stdin:
        before = sim.accepted_steps
        start = time.perf_counter()
        sim.advance(TICK)
        print(1e3 * (time.perf_counter() - start), sim.accepted_steps - before, flush=True)


def start_worker(args, pythonpath: str | None) -> subprocess.Popen:
    env = dict(os.environ)
    if pythonpath:
        env['PYTHONPATH'] = os.pathsep.join(filter(None, [pythonpath, env.get('PYTHONPATH')]))
    return subprocess.Popen([sys.executable, __file__, '--worker', '--n', str(args.n),
                             '--threads', str(args.threads)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True, env=env)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--base', help='git revision to compare against')
    parser.add_argument('--n', type=int, default=20_000, help='particles of the mix')
    parser.add_argument('--ticks', type=int, default=150)
    parser.add_argument('--threads', type=int, default=numba.config.NUMBA_NUM_THREADS)
    parser.add_argument('--steps-may-differ', action='store_true',
                        help='compare engines whose results differ by round-off')
    parser.add_argument('--json', action='store_true')
    parser.add_argument('--worker', action='store_true', help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args.n, args.threads)
        return
    if not args.base:
        parser.error('--base is required')
    with tempfile.TemporaryDirectory(prefix='particle_sim_ab_') as tmp:
        export_base(args.base, Path(tmp))
        procs = {'base': start_worker(args, tmp), 'work': start_worker(args, None)}
        try:
            for name, proc in procs.items():
                line = 'start'
                while line and not line.startswith(('ready', 'error')):  # past any notices
                    line = proc.stdout.readline()
                line = line.strip()
                if line != 'ready':
                    where = args.base if name == 'base' else 'the working tree'
                    raise SystemExit(f'the engine at {where} cannot run this bench (today\'s '
                                     f'bv_reference.yaml and request): {line or "no answer"}')
            ms = {name: [] for name in procs}
            steps = {name: [] for name in procs}
            for tick in range(args.ticks):
                for name, proc in procs.items():
                    time.sleep(GAP)
                    proc.stdin.write('advance\n')
                    proc.stdin.flush()
                    took, taken = proc.stdout.readline().split()
                    ms[name].append(float(took))
                    steps[name].append(int(taken))
                if steps['base'][-1] != steps['work'][-1] and not args.steps_may_differ:
                    raise SystemExit(f"tick {tick}: the engines took different steps "
                                     f"{ {name: taken[-1] for name, taken in steps.items()} }")
        finally:
            for proc in procs.values():
                proc.stdin.close()
                proc.wait(timeout=60)
    base, work = np.array(ms['base']), np.array(ms['work'])
    base_steps, work_steps = np.array(steps['base']), np.array(steps['work'])
    windows = [{'ticks': [a, min(b, args.ticks)], 'base_ms': float(np.median(base[a:b])),
                'work_ms': float(np.median(work[a:b])),
                'median_ratio': float(np.median(base[a:b] / work[a:b])),
                'base_steps': int(base_steps[a:b].sum()), 'work_steps': int(work_steps[a:b].sum()),
                'per_step_ratio': float(np.median(base[a:b] / base_steps[a:b]
                                                  / (work[a:b] / work_steps[a:b])))}
               for a, b in WINDOWS if a < args.ticks]
    result = {'base': args.base, 'n': args.n, 'threads': args.threads, 'windows': windows}
    if args.json:
        print(json.dumps(result))
        return
    print(f'{args.n} of the mix, {args.threads} thread(s), base {args.base} against the working '
          'tree (ms a tick, medians; ratio = base / work, the median of per-tick ratios):')
    for w in windows:
        steps = (f"  steps {w['base_steps']} / {w['work_steps']}, "
                 f"per step {w['per_step_ratio']:.3f}" if args.steps_may_differ else '')
        print(f"  ticks {w['ticks'][0]:3d}-{w['ticks'][1]:3d}: base {w['base_ms']:6.2f}  "
              f"work {w['work_ms']:6.2f}  ratio {w['median_ratio']:.3f}{steps}")


if __name__ == '__main__':
    main()

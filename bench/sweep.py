"""Sweep benchmark (SPEC §7, issue 11 point 4): a 1e6-trajectory sweep on Dask distributed.

    .venv/bin/python bench/sweep.py [--kappas 10] [--radii 10] [--count 10000]
        [--duration 0.01] [--json]        (smoke test: --kappas 2 --radii 2 --count 500)

The sweep: the bidirectional vortex (msg_configs/bv_reference.yaml with the SRM gas,
rho_f = 0.3 kg/m^3, drag only, wall at r/a = 0.99, tolerance 1e-6), a grid of `--kappas` values
of kappa in [0.01, 0.1] by `--radii` start radii r/a in [0.05, 0.9] (100 points by default),
`--count` particles per point (one task each) injected at z/a = 0.001 with theta uniform,
r/a jittered by 0.04 and D uniform in 1..50 um, run for `--duration` s of simulated time
(0.01 s = 5 flow times a/U: the particles' early, stiff part; a point is then ~1 s of one core).

Each configuration runs `particle-sim sweep` as a subprocess, as a user does:

- `--workers 1` and `--workers 2`: a LocalCluster of that many one-thread worker processes;
- `--scheduler`: a `dask scheduler` and two `dask worker --nthreads 1 --no-nanny` processes
  started here, on 127.0.0.1, before the sweep (the multi-machine path, on one machine);
- the growth check: the same sweep with a quarter of the points on two local workers, to show
  that the client's and a worker's peak memory do not grow with the number of points.

Wall time is the subprocess's (cluster start, numba cache load in each worker, and shutdown
included; the scheduler and its workers are started before the clock starts). `cores_used` is
the workers' CPU seconds over the wall time: the cores the sweep actually got, which on a shared
machine bounds the speedup (the 1-minute load average before and after each run is beside it).
Peak memory: the largest resident set seen, polled every 0.1 s with psutil, of the
client process and of each worker process. The rows of every configuration are checked equal
(fates dataset sorted by point and id, and summary.csv). The machine has 2 cores and is shared
with other work: figures vary by ~10-20 % between runs.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import psutil
import pyarrow.dataset as ds

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def sweep_text(kappas: int, radii: int, count: int, duration: float) -> str:
    kappa = [round(float(k), 4) for k in np.linspace(0.01, 0.1, kappas)]
    r = [round(float(v), 4) for v in np.linspace(0.05, 0.9, radii)]
    return f"""params: {REPO / 'msg_configs' / 'bv_reference.yaml'}
set: {{gas.density: 0.3, wall_radius_ratio: 0.99, tolerance: 1.0e-6,
      forces: {{faxen: false, virtual_mass: false, pressure_gradient: false, saffman: false,
               gravity: false}}}}
grid:
  bv.kappa: {kappa}
  request.position.r: {r}
request: {{count: {count}, position: {{r: 0.5, z: 0.001}}, spread: {{r: 0.04, theta: 6.283}},
          diameter: {{min: 1.0e-6, max: 50.0e-6}}}}
until_done: false
duration: {duration}
seed: 0
batch: {count}
"""


def watch(procs: list[psutil.Process], client: subprocess.Popen) -> dict[str, float]:
    """Poll until `client` exits: peak RSS (MB) of the client and of the largest worker (the
    client's child processes, and `procs`), and the CPU seconds (user + system) the workers
    used, last seen before each exited."""
    me = psutil.Process(client.pid)
    peak = {'client_mb': 0.0, 'worker_mb': 0.0}
    cpu: dict[int, float] = {}
    while client.poll() is None:
        try:
            peak['client_mb'] = max(peak['client_mb'], me.memory_info().rss / 1e6)
            for p in procs + me.children(recursive=True):
                peak['worker_mb'] = max(peak['worker_mb'], p.memory_info().rss / 1e6)
                t = p.cpu_times()
                cpu[p.pid] = t.user + t.system
        except psutil.Error:
            pass  # a process ended between listing and reading
        time.sleep(0.1)
    return {**peak, 'worker_cpu_s': sum(cpu.values())}


def run_sweep(sweep: Path, out: Path, extra: list[str], procs=()) -> dict:
    cmd = [str(BIN / 'particle-sim'), 'sweep', str(sweep), '--out', str(out), '--no-progress',
           *extra]
    load = os.getloadavg()[0]
    started = time.perf_counter()
    client = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    peak = watch(list(procs), client)
    stdout, stderr = client.communicate()
    wall = time.perf_counter() - started
    if client.returncode:
        raise SystemExit(f'{" ".join(cmd)} failed ({client.returncode}):\n{stderr}')
    return {'wall_s': round(wall, 2), **{k: round(v, 1) for k, v in peak.items()},
            'cores_used': round(peak['worker_cpu_s'] / wall, 2),
            'load_before_after': (round(load, 1), round(os.getloadavg()[0], 1)),
            'output': stdout.strip()}


def with_scheduler(sweep: Path, out: Path, logs: Path) -> dict:
    """The sweep through a scheduler and two workers started here as separate processes."""
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        port = s.getsockname()[1]
    address = f'tcp://127.0.0.1:{port}'
    log = logs.open('w')
    procs = [subprocess.Popen([str(BIN / 'dask'), 'scheduler', '--host', '127.0.0.1', '--port',
                               str(port), '--no-dashboard', '--dashboard-address', '127.0.0.1:0'],
                              stdout=log, stderr=log)]
    try:
        for name in ('w1', 'w2'):
            procs.append(subprocess.Popen(
                [str(BIN / 'dask'), 'worker', address, '--host', '127.0.0.1', '--nthreads', '1',
                 '--no-nanny', '--no-dashboard', '--name', name], stdout=log, stderr=log))
        from distributed import Client

        with Client(address, timeout=60) as c:
            c.wait_for_workers(2, timeout=60)
        return run_sweep(sweep, out, ['--scheduler', address],
                         [psutil.Process(p.pid) for p in procs[1:]])
    finally:
        for p in reversed(procs):
            p.terminate()
            p.wait(timeout=30)
        log.close()


def same_rows(a: Path, b: Path) -> bool:
    def table(out):
        t = ds.dataset(out / 'fates', format='parquet').to_table()
        return t.sort_by([('point', 'ascending'), ('id', 'ascending')])

    return (table(a).equals(table(b))
            and (a / 'summary.csv').read_text() == (b / 'summary.csv').read_text())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--kappas', type=int, default=10)
    ap.add_argument('--radii', type=int, default=10)
    ap.add_argument('--count', type=int, default=10000)
    ap.add_argument('--duration', type=float, default=0.01)
    ap.add_argument('--json', action='store_true')
    args = ap.parse_args()
    results = {'points': args.kappas * args.radii, 'count': args.count,
               'trajectories': args.kappas * args.radii * args.count}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        sweep = tmp / 'sweep.yaml'
        sweep.write_text(sweep_text(args.kappas, args.radii, args.count, args.duration))
        small = tmp / 'small.yaml'
        small.write_text(sweep_text(max(1, args.kappas // 2), max(1, args.radii // 2),
                                    args.count, args.duration))
        for name, extra in (('workers_1', ['--workers', '1']), ('workers_2', ['--workers', '2'])):
            results[name] = run_sweep(sweep, tmp / name, extra)
            print(name, results[name], file=sys.stderr)
        results['scheduler_2_workers'] = with_scheduler(sweep, tmp / 'scheduler',
                                                        tmp / 'dask.log')
        print('scheduler', results['scheduler_2_workers'], file=sys.stderr)
        results['quarter_points_workers_2'] = run_sweep(small, tmp / 'small', ['--workers', '2'])
        results['quarter_points_workers_2']['points'] = \
            max(1, args.kappas // 2) * max(1, args.radii // 2)
        results['rows_identical'] = (same_rows(tmp / 'workers_1', tmp / 'workers_2')
                                     and same_rows(tmp / 'workers_1', tmp / 'scheduler'))
    one = results['workers_1']['wall_s']
    results['speedup_2_workers'] = round(one / results['workers_2']['wall_s'], 2)
    results['speedup_scheduler'] = round(one / results['scheduler_2_workers']['wall_s'], 2)
    if args.json:
        print(json.dumps(results, indent=1))
    else:
        for key, value in results.items():
            print(f'{key}: {value}')


if __name__ == '__main__':
    main()

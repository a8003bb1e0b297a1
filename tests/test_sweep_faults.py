"""Sweeps survive faults: a Dask worker SIGKILLed mid-sweep behind a hand-started scheduler, and
a sweep interrupted (SIGINT) then resumed. Everything listens on 127.0.0.1 and is stopped."""

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from sweep_helpers import FOUR_POINTS, TASKS, cli, rows, task_files, write

pytestmark = pytest.mark.slow

DASK = Path(sys.executable).parent / 'dask'


def wait_for(predicate, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise AssertionError(f'timed out waiting for {what}')
        time.sleep(0.05)


@pytest.fixture(scope='module')
def reference(tmp_path_factory):
    """The four-point sweep uninterrupted on a local cluster of two workers."""
    tmp = tmp_path_factory.mktemp('reference')
    sweep = write(tmp / 'four.yaml', FOUR_POINTS)
    out = cli('sweep', sweep, '--out', tmp / 'out', '--workers', 2)
    assert out.returncode == 0, out.stderr
    return sweep, tmp / 'out'


@pytest.fixture
def scheduler_and_two_workers(tmp_path):
    """`dask scheduler` and two `dask worker --no-nanny` processes on 127.0.0.1: (address,
    [worker processes]); all stopped afterwards."""
    from distributed import Client

    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        port = s.getsockname()[1]
    address = f'tcp://127.0.0.1:{port}'
    logs = open(tmp_path / 'dask.log', 'w')  # noqa: SIM115
    procs = [subprocess.Popen([DASK, 'scheduler', '--host', '127.0.0.1', '--port', str(port),
                               '--no-dashboard', '--dashboard-address', '127.0.0.1:0'],
                              stdout=logs, stderr=logs)]
    try:
        for name in ('w1', 'w2'):
            procs.append(subprocess.Popen(
                [DASK, 'worker', address, '--host', '127.0.0.1', '--nthreads', '1',
                 '--no-nanny', '--no-dashboard', '--name', name], stdout=logs, stderr=logs))
        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=60)
        yield address, procs[1:]
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        logs.close()


def test_a_worker_killed_mid_sweep_loses_and_duplicates_nothing(reference, tmp_path,
                                                                 scheduler_and_two_workers):
    sweep, ref = reference
    address, workers = scheduler_and_two_workers
    out = tmp_path / 'out'
    run = cli('sweep', sweep, '--out', out, '--scheduler', address, popen=True)
    try:
        wait_for(lambda: task_files(out) >= 4 or run.poll() is not None, 120, 'four tasks')
        assert run.poll() is None and task_files(out) < TASKS, 'the sweep ended before the kill'
        os.kill(workers[0].pid, signal.SIGKILL)
        stdout, stderr = run.communicate(timeout=180)
    finally:
        if run.poll() is None:
            run.kill()
    assert workers[0].wait(timeout=10) == -signal.SIGKILL
    assert run.returncode == 0, stderr
    assert '4 of 4 points done' in stdout
    table = rows(out)
    assert table.equals(rows(ref))  # every row present exactly once, the same values
    assert (out / 'summary.csv').read_text() == (ref / 'summary.csv').read_text()


def test_an_interrupted_sweep_resumes_to_the_same_rows(reference, tmp_path):
    sweep, ref = reference
    out = tmp_path / 'out'
    run = cli('sweep', sweep, '--out', out, '--workers', 2, popen=True)
    try:
        wait_for(lambda: task_files(out) >= 4 or run.poll() is not None, 120, 'four tasks')
        assert run.poll() is None, 'the sweep ended before the interrupt'
        run.send_signal(signal.SIGINT)
        _, stderr = run.communicate(timeout=60)
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == 130, stderr
    assert '--resume' in stderr
    written = task_files(out)
    assert 0 < written < TASKS
    resumed = cli('sweep', sweep, '--out', out, '--workers', 2, '--resume')
    assert resumed.returncode == 0, resumed.stderr
    skipped = int(resumed.stdout.split('(')[1].split()[0])
    assert skipped >= written  # tasks finishing as the interrupt came are kept too
    assert rows(out).equals(rows(ref))
    assert (out / 'summary.csv').read_text() == (ref / 'summary.csv').read_text()

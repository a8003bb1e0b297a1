"""The Dask client of a sweep: a LocalCluster of worker processes, or a running scheduler.

The same tasks go to either: `--scheduler ADDRESS` (`tcp://host:8786`, from `dask scheduler`,
dask-jobqueue, Kubernetes) is used as it is; without it a LocalCluster of `workers` processes
(default: the cores) with one thread each listens on 127.0.0.1 only. Workers must see the output
directory at the same path (one machine, or a shared file system). `WarmTracer` compiles (or
loads from numba's disk cache) the tracer kernels once as each worker starts, not in its first
task.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterator
from contextlib import contextmanager

from distributed import Client, LocalCluster, WorkerPlugin

from .spec import SweepError

CONNECT_TIMEOUT = 10.0  # s to reach a scheduler
TASK_RETRIES = 2  # Dask retries of a task that raised, before it is reported as failed


class WarmTracer(WorkerPlugin):
    """Compile or load the tracer kernels when a worker starts."""

    name = 'particle-sim-warm-tracer'

    def setup(self, worker) -> None:
        from ..engine.simulation import Simulation
        from ..physics.parameters import scenario

        Simulation(scenario()).warm_up()


@contextmanager
def dask_client(scheduler: str | None, workers: int | None,
                timeout: float = CONNECT_TIMEOUT) -> Iterator[Client]:
    """A connected Client: to `scheduler` (within `timeout` s, else SweepError naming the
    address) or to a new LocalCluster of `workers` processes; closed on exit."""
    if scheduler:
        try:
            client = Client(scheduler, timeout=timeout)
        except (OSError, TimeoutError, ValueError) as exc:
            raise SweepError('--scheduler', f'cannot reach {scheduler} within {timeout:g} s '
                             f'({exc})') from None
        with client:
            client.register_plugin(WarmTracer())
            yield client
        return
    n = workers or os.cpu_count() or 1
    # No dashboard; the scheduler's HTTP server (health, metrics) on any free local port.
    with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host='127.0.0.1',
                      dashboard_address=None, silence_logs=logging.ERROR,
                      scheduler_kwargs={'dashboard_address': '127.0.0.1:0'}) as cluster, \
            Client(cluster) as client:
        client.register_plugin(WarmTracer())
        yield client

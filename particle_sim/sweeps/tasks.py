"""What a Dask worker runs: one batch of a grid point's particles, or one step of a bisection.

Tasks are small frozen descriptions (parameters, the request, the stop rule, a seed, where to
write); the worker builds the Simulation, runs it and writes its own Parquet file, and returns
only counts (or a bracket): the client never holds fate rows. Each task's seed comes from the
sweep's seed and the task's identity (`task_seed`), never from the order of completion, so the
rows do not depend on the number of workers. The tracer runs on one numba thread per task:
Dask's workers and threads are the parallelism.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..engine.critical_diameter import (
    Bracket,
    end_problem,
    monotone_violations,
    reaches_wall,
    request_start,
)
from ..engine.request import parse_request
from ..engine.simulation import Simulation, request_defaults
from ..physics.parameters import Scenario
from .outputs import COUNTS, batch_file, write_fates

CHECK_DIAMETERS = 8  # diameters spread over [min, max] checked against a final bracket


def task_seed(sweep_seed: int, *identity: int) -> int:
    """A 32-bit seed from the sweep's seed and a task's identity (point, batch)."""
    return int(np.random.SeedSequence(sweep_seed, spawn_key=identity).generate_state(1)[0])


def _one_numba_thread() -> None:
    import numba

    numba.set_num_threads(1)  # per calling thread: a Dask worker thread is one core


@dataclass(frozen=True)
class BatchTask:
    """Particles first .. first + request['count'] - 1 of grid point `point` (SI `end`, s)."""

    point: int
    batch: int
    first: int
    params: dict[str, Any]
    request: dict[str, Any]
    end: float
    until_done: bool
    seed: int
    values: dict[str, Any]
    path: str
    schema: Any = field(repr=False)  # pyarrow.Schema of the fates dataset


def batch_tasks(sweep, point, fates: Path, schema) -> list[BatchTask]:
    """The tasks of grid point `point` of `sweep` (`spec.Sweep`, `spec.Point`): its particles
    in batches of at most `sweep.batch`; a diameter list is rotated so that every particle
    keeps the diameter it would have in one batch."""
    count = point.request['count']
    out = []
    for b, first in enumerate(range(0, count, sweep.batch)):
        req = dict(point.request, count=min(sweep.batch, count - first))
        if isinstance(req['diameter'], list):
            k = first % len(req['diameter'])
            req['diameter'] = req['diameter'][k:] + req['diameter'][:k]
        out.append(BatchTask(point.index, b, first, point.params, req, point.end,
                             sweep.until_done, task_seed(sweep.seed, point.index, b),
                             point.values, str(batch_file(fates, point.index, b)), schema))
    return out


def run_batch(task: BatchTask) -> dict[str, int]:
    """Run the batch to its end (or until done), write its fates file; return its counts."""
    _one_numba_thread()
    sc = Scenario(task.params)
    sim = Simulation(sc, seed=task.seed)
    ids = sim.inject(parse_request(json.dumps(task.request), request_defaults(sc)))
    counts = dict.fromkeys(COUNTS, 0)
    counts['injected'] = len(ids)
    rows = []
    for batch in sim.run(task.end, 1.0 / sc['publish_rate'], task.until_done):
        for name, k in batch.counts().items():
            counts[name] += k
        rows += [row for row in batch.to_dicts() if row['type'] != 'rebound']  # fates only
    counts['still_live'] = sim.particles.n
    for row in rows:
        row['id'] += task.first
    write_fates(Path(task.path), rows, task.point, task.values, task.schema, counts)
    return counts


@dataclass(frozen=True)
class StartTask:
    """A grid point's bisection: its parameters, request (count 1), simulated end (s) and seed."""

    point: int
    params: dict[str, Any]
    request: dict[str, Any]
    end: float
    seed: int


@dataclass(frozen=True)
class Bisection:
    """A bisection's state between tasks: the bracket (m), or the problem that stopped it, and
    the diameters (m) found to contradict the final bracket."""

    bracket: Bracket
    problem: str | None = None
    violations: tuple[float, ...] = ()


def _start(task: StartTask):
    _one_numba_thread()
    sc = Scenario(task.params)
    req = parse_request(json.dumps(task.request), request_defaults(sc))
    return sc, request_start(sc, req, task.seed)


def bisection_ends(task: StartTask, low: float, high: float) -> Bisection:
    """Evaluate both ends of [low, high] (m): the first link of a bisection's chain."""
    sc, start = _start(task)
    low_hit, high_hit = reaches_wall(sc, [start, start], [low, high], task.end)
    return Bisection(Bracket(low, high, 2), end_problem(low, high, low_hit, high_hit))


def bisection_step(state: Bisection, task: StartTask) -> Bisection:
    """Evaluate the bracket's midpoint and keep the half that holds the critical diameter."""
    if state.problem:
        return state
    sc, start = _start(task)
    hit = reaches_wall(sc, [start], [state.bracket.midpoint], task.end)[0]
    return replace(state, bracket=state.bracket.narrowed(bool(hit)))


def bisection_check(state: Bisection, task: StartTask, low: float, high: float) -> Bisection:
    """Evaluate CHECK_DIAMETERS diameters spread evenly inside (low, high) (m) in one batch and
    record those whose fate contradicts the final bracket (the fate is not monotone in D)."""
    if state.problem:
        return state
    sc, start = _start(task)
    diameters = np.linspace(low, high, CHECK_DIAMETERS + 2)[1:-1]
    hit = reaches_wall(sc, [start] * len(diameters), diameters, task.end)
    b = state.bracket
    return Bisection(Bracket(b.lower, b.upper, b.evaluations + len(diameters)),
                     violations=tuple(monotone_violations(b, diameters, hit)))

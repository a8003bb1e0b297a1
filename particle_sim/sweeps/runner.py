"""`particle-sim sweep`, client side: submit every grid point's batches, follow them to the end.

The client submits task descriptions (`tasks.batch_tasks`) under deterministic keys, with Dask's
retries, and keeps only each task's counts as it finishes; the workers write the fates. A task
that still fails after its retries is reported with its point and reason while the others run
on. `summary.csv` is rewritten (at most once a second, and at the end or on an interrupt) with
every point whose batches are all done, in grid order. `DIR/sweep.json` records the sweep's
digest: `--resume` continues only the same sweep, and skips every task whose file is there.
"""

from __future__ import annotations

import json
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from distributed import Client, as_completed

from .cluster import TASK_RETRIES
from .outputs import SUMMARY_COUNTS, fates_schema, finished, grid_type, write_summary
from .spec import Sweep, SweepError
from .tasks import batch_tasks, run_batch

SUMMARY_EVERY = 1.0  # s between rewrites of summary.csv while the sweep runs


@dataclass
class SweepResult:
    """Counts per complete point, and the reason of every failed task by point."""

    complete: dict[int, dict[str, int]] = field(default_factory=dict)
    failed: dict[int, str] = field(default_factory=dict)
    skipped: int = 0  # tasks already written (resume)


def prepare(out: Path, sweep: Sweep, resume: bool) -> Path:
    """Create `out/fates`; refuse a directory holding another sweep, or this one without
    --resume (nothing there is changed). Returns the fates directory."""
    fates = out / 'fates'
    identity = out / 'sweep.json'
    digest = sweep.digest()
    if identity.exists():
        there = json.loads(identity.read_text()).get('digest')
        if there != digest:
            raise SweepError('--out', f'{out} holds another sweep (its sweep.json differs); '
                             'choose another directory')
        if not resume:
            raise SweepError('--out', f'{out} holds this sweep already: give --resume to '
                             'continue it, or choose another directory')
    elif fates.exists() and any(fates.iterdir()):
        raise SweepError('--out', f'{fates} is not empty and has no sweep.json')
    fates.mkdir(parents=True, exist_ok=True)
    identity.write_text(json.dumps({'digest': digest, 'file': str(sweep.path),
                                    'points': len(sweep.points)}, indent=1))
    return fates


def run(sweep: Sweep, out: Path, client: Client, resume: bool = False,
        progress: bool = True) -> SweepResult:
    """Run (or resume) `sweep` into `out` on `client`; KeyboardInterrupt leaves a valid,
    resumable directory."""
    from tqdm import tqdm

    fates = prepare(out, sweep, resume)
    schema = fates_schema({k: grid_type(v) for k, v in sweep.grid.items()})
    done = finished(fates)
    tasks = [t for p in sweep.points for t in batch_tasks(sweep, p, fates, schema)]
    result = SweepResult()
    totals = _Totals(result, Counter(t.point for t in tasks))
    todo = []
    for t in tasks:
        if (t.point, t.batch) in done:
            totals.add(t.point, done[t.point, t.batch])
            result.skipped += 1
        else:
            todo.append(t)
    summary = out / 'summary.csv'
    tag = sweep.digest()[:12]
    futures = client.map(run_batch, todo, key=[f'particle-sim-sweep-{tag}-{t.point}-{t.batch}'
                                                for t in todo], retries=TASK_RETRIES)
    point_of = {f.key: t.point for f, t in zip(futures, todo, strict=True)}
    del todo, tasks
    written = time.monotonic()
    try:
        with tqdm(total=len(futures) + result.skipped, initial=result.skipped, unit='task',
                  desc='sweep', file=sys.stderr, disable=None if progress else True) as bar:
            for future in as_completed(futures):
                point = point_of[future.key]
                if future.status == 'finished':
                    totals.add(point, future.result())
                else:
                    result.failed.setdefault(point, _reason(future))
                future.release()
                bar.update()
                if time.monotonic() - written > SUMMARY_EVERY:
                    _summary(summary, sweep, result)
                    written = time.monotonic()
    except KeyboardInterrupt:
        client.cancel(futures)
        raise
    finally:
        _summary(summary, sweep, result)
    return result


class _Totals:
    """Counts summed over a point's batches; a point enters `result.complete` with its last."""

    def __init__(self, result: SweepResult, batches: Counter):
        self.result, self.remaining = result, batches
        self.partial: dict[int, dict[str, int]] = {}

    def add(self, point: int, counts: dict[str, int]) -> None:
        total = self.partial.setdefault(point, dict.fromkeys(SUMMARY_COUNTS, 0))
        for k in SUMMARY_COUNTS:
            total[k] += counts[k]
        self.remaining[point] -= 1
        if self.remaining[point] == 0:
            self.result.complete[point] = self.partial.pop(point)


def _reason(future) -> str:
    try:
        exc = future.exception()
    except Exception as err:  # the future was cancelled or lost with its worker
        exc = err
    return f'{type(exc).__name__}: {exc}'


def _summary(path: Path, sweep: Sweep, result: SweepResult) -> None:
    write_summary(path, list(sweep.grid), [(p.values, result.complete[p.index])
                                           for p in sweep.points if p.index in result.complete])

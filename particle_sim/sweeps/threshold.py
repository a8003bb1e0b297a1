"""`particle-sim threshold`, client side: the critical diameter of every grid point on Dask.

Each point's bisection is a chain of tasks submitted at once (the client never waits between
links): `bisection_ends` evaluates threshold.min and threshold.max (min must not reach the wall,
max must), then `Bracket.steps_to(precision)` links of `bisection_step` each halve the bracket,
then `bisection_check` evaluates `tasks.CHECK_DIAMETERS` diameters spread over (min, max) and
reports any whose fate contradicts the final bracket: the fate is then not monotone in D there,
and the bisection's answer is one of several crossings. Every evaluation starts the point's one
particle (the request with count 1, its start drawn with the seed of the point) with the
diameter under test. `critical_diameter` is the bracket's upper end: the smallest diameter
seen to reach the wall.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from pathlib import Path

from distributed import Client, as_completed

from ..engine.critical_diameter import Bracket
from .cluster import TASK_RETRIES
from .outputs import cell, write_thresholds
from .spec import Sweep
from .tasks import Bisection, StartTask, bisection_check, bisection_ends, bisection_step, task_seed


@dataclass(frozen=True)
class PointThreshold:
    """A point's result: the final bisection state, or the reason its chain failed."""

    index: int
    state: Bisection | None
    error: str | None = None

    def row(self) -> list:
        """critical_diameter, lower, upper (m), evaluations; nan where there is no answer."""
        if self.state is None or self.state.problem:
            evaluations = self.state.bracket.evaluations if self.state else 0
            return [math.nan, math.nan, math.nan, evaluations]
        b = self.state.bracket
        return [b.upper, b.lower, b.upper, b.evaluations]

    def problem(self) -> str | None:
        """Why the row is not a clean answer (bracket, monotonicity, a failed task), or None."""
        if self.error:
            return self.error
        if self.state.problem:
            return self.state.problem
        if self.state.violations:
            return ('fate not monotone in the diameter: '
                    + ', '.join(f'{d:.4g} m' for d in self.state.violations)
                    + f' contradict the bracket [{self.state.bracket.lower:.4g}, '
                    f'{self.state.bracket.upper:.4g}] m')
        return None


def run(sweep: Sweep, out: Path, client: Client, progress: bool = True
        ) -> list[PointThreshold]:
    """Bisect every grid point of `sweep` on `client`; write thresholds.csv and the plot."""
    from tqdm import tqdm

    spec = sweep.require_threshold()
    out.mkdir(parents=True, exist_ok=True)
    steps = Bracket(spec.min, spec.max, 0).steps_to(spec.precision)
    tag = sweep.digest()[:12]
    finals = {}
    for p in sweep.points:
        task = StartTask(p.index, p.params, dict(p.request, count=1), p.end,
                         task_seed(sweep.seed, p.index))
        key = f'particle-sim-threshold-{tag}-{p.index}'
        link = client.submit(bisection_ends, task, spec.min, spec.max, key=f'{key}-ends',
                             retries=TASK_RETRIES)
        for k in range(steps):
            link = client.submit(bisection_step, link, task, key=f'{key}-step{k}',
                                 retries=TASK_RETRIES)
        final = client.submit(bisection_check, link, task, spec.min, spec.max,
                              key=f'{key}-check', retries=TASK_RETRIES)
        finals[final.key] = (p.index, final)
    results = {}
    with tqdm(total=len(finals), unit='point', desc='threshold', file=sys.stderr,
              disable=None if progress else True) as bar:
        for future in as_completed([f for _, f in finals.values()]):
            index = finals[future.key][0]
            if future.status == 'finished':
                results[index] = PointThreshold(index, future.result())
            else:
                results[index] = PointThreshold(index, None, f'task failed: '
                                                f'{type(future.exception()).__name__}: '
                                                f'{future.exception()}')
            future.release()
            bar.update()
    ordered = [results[p.index] for p in sweep.points]
    write_thresholds(out / 'thresholds.csv', list(sweep.grid),
                     [(p.values, r.row()) for p, r in zip(sweep.points, ordered, strict=True)])
    plot(out / 'thresholds.png', sweep, ordered)
    return ordered


def plot(path: Path, sweep: Sweep, results: list[PointThreshold]) -> None:
    """The critical diameter (um) against each grid key, one panel per key; the points that
    share the other keys' values joined by a line."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    keys = list(sweep.grid)
    fig, axes = plt.subplots(1, len(keys), figsize=(4.6 * len(keys), 3.8), squeeze=False)
    for ax, key in zip(axes[0], keys, strict=True):
        lines: dict[tuple, list[tuple]] = {}
        for p, r in zip(sweep.points, results, strict=True):
            others = tuple((k, cell(p.values[k])) for k in keys if k != key)
            lines.setdefault(others, []).append((cell(p.values[key]), r.row()[0] * 1e6))
        for others, xy in lines.items():
            label = ', '.join(f'{k} = {v}' for k, v in others) or 'critical diameter'
            ax.plot([str(x) if isinstance(x, str) else x for x, _ in xy], [y for _, y in xy],
                    'o-', ms=4, label=label)
        ax.set(xlabel=key, ylabel='critical diameter D (um)',
               title='smallest D reaching r/a = wall_radius_ratio')
        ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

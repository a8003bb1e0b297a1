"""Study name -> function(out_dir) writing `name`.png and `name`.csv; `study all` runs them all,
in as many worker processes as there are cores (each study is independent and deterministic,
and most of a study's time is matplotlib's, which one process runs on one core)."""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed

from . import (
    bv_forces,
    bv_trajectories,
    flow_profiles,
    hot_spots,
    srm_forces,
    srm_trajectories,
)

STUDIES: dict[str, Callable] = {
    'fig3_3': flow_profiles.fig3_3,
    'srm_profiles': flow_profiles.srm_profiles,
    'fig4_1': srm_forces.fig4_1,
    'fig4_2': srm_forces.fig4_2,
    'fig4_3': srm_forces.fig4_3,
    'fig4_4': srm_forces.fig4_4,
    'fig4_5': srm_trajectories.fig4_5,
    'fig4_6': srm_trajectories.fig4_6,
    'fig4_7': srm_trajectories.fig4_7,
    'srm_checks': srm_trajectories.srm_checks,
    'fig5_1': bv_forces.fig5_1,
    'fig5_2': bv_forces.fig5_2,
    'fig5_3': bv_forces.fig5_3,
    'fig5_4': bv_trajectories.fig5_4,
    'fig5_5': bv_trajectories.fig5_5,
    'fig5_6': bv_trajectories.fig5_6,
    'fig5_7': bv_trajectories.fig5_7,
    'fig5_8': bv_trajectories.fig5_8,
    'fig5_9': bv_trajectories.fig5_9,
    'bv_checks': bv_trajectories.bv_checks,
    'hot-spots': hot_spots.hot_spots,
}


def run(name: str, out, progress: bool = True, jobs: int | None = None) -> dict[str, dict]:
    """Run study `name` (or every study for 'all') into `out`, in `jobs` processes (default:
    one per core; 1: in this process); returns each study's summary, in STUDIES order."""
    if name != 'all' and name not in STUDIES:
        raise KeyError(f'unknown study {name!r}; choose all or one of {", ".join(STUDIES)}')
    if jobs is not None and jobs < 1:
        raise ValueError(f'jobs must be at least 1, got {jobs}')
    names = list(STUDIES) if name == 'all' else [name]
    jobs = min(len(names), jobs or os.cpu_count() or 1)
    from tqdm import tqdm
    bar = tqdm(total=len(names), desc='studies', unit='figure', disable=not progress)
    results = {}
    if jobs == 1:
        for n in names:
            results[n] = STUDIES[n](out)
            bar.update()
    else:
        # spawn: a forked child would inherit the parent's threads' state (numba, tqdm)
        with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context('spawn')) as pool:
            # the trajectory studies at the end are the slowest: they go first
            futures = {pool.submit(STUDIES[n], out): n for n in reversed(names)}
            for future in as_completed(futures):
                results[futures[future]] = future.result()
                bar.update()
    bar.close()
    return {n: results[n] for n in names}

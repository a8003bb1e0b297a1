"""Study name -> function(out_dir) writing `name`.png and `name`.csv; `study all` runs them all."""

from __future__ import annotations

from collections.abc import Callable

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


def run(name: str, out, progress: bool = True) -> dict[str, dict]:
    """Run study `name` (or every study for 'all') into `out`; returns each study's summary."""
    if name != 'all' and name not in STUDIES:
        raise KeyError(f'unknown study {name!r}; choose all or one of {", ".join(STUDIES)}')
    names = list(STUDIES) if name == 'all' else [name]
    from tqdm import tqdm
    results = {}
    for n in tqdm(names, desc='studies', unit='figure', disable=not progress):
        results[n] = STUDIES[n](out)
    return results

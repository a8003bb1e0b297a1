"""The engine's tabulated profiles against the exact flow profiles they interpolate."""

import numpy as np
import pytest

from particle_sim.engine.profile_table import S_MAX, table_profile, tabulate
from particle_sim.flows.bidirectional_vortex import bv_profile
from particle_sim.flows.solid_rocket_motor import srm_profile

CASES = [(bv_profile, [0.05, 250.0]), (bv_profile, [0.01, 500.0]), (bv_profile, [0.1, 100.0]),
         (srm_profile, [0.001]), (srm_profile, [0.01]), (srm_profile, [0.0])]


@pytest.mark.parametrize(('profile', 'prm'), CASES)
def test_table_matches_exact_profile(profile, prm):
    prm = np.array(prm)
    coef = tabulate(profile, prm)
    rng = np.random.default_rng(1)
    s_values = np.concatenate([rng.uniform(0, S_MAX, 2000), [0.0, 1e-12, 0.5, 1.0, S_MAX * 0.999]])
    exact = np.array([profile(s, prm) for s in s_values])
    table = np.array([table_profile(coef, s) for s in s_values])
    scale = np.abs(exact).max(axis=0) + 1e-300  # per quantity: P, P', P'', Q, ...
    err = (np.abs(table - exact) / scale).max(axis=0)
    assert err[[0, 3, 6]].max() < 1e-12  # values
    assert err[[1, 4, 7]].max() < 1e-10  # first derivatives
    assert err[[2, 5, 8]].max() < 1e-7  # second derivatives (only in the Laplacian)

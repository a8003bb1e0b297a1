"""Bidirectional vortex (thesis eqs 3.26–3.28, regularised as in docs/FLOWS.md), nondimensional."""

import numpy as np
import pytest

from particle_sim.flows import BidirectionalVortex, bv_profile
from particle_sim.flows.series import SMALL_U

KAPPA = 0.05
V = 250.0
FLOW = BidirectionalVortex(KAPPA, V)
C = np.sqrt(V)


def profiles(r: np.ndarray) -> np.ndarray:
    """Profile tuples (N, 9) at radii r."""
    return np.array([bv_profile(ri * ri, FLOW.params) for ri in r])


def regularised(r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u_r, u_theta, u_z / z) of the regularised BV written in r, independently of the code."""
    w = 1.0 - np.cosh(C * r) / np.cosh(C)
    s = r * r
    return (
        -(KAPPA / r) * np.sin(np.pi * s) * w,
        (1.0 - np.exp(-V * s / 4.0)) * w / r,
        2.0 * np.pi * KAPPA * np.cos(np.pi * s) * w,
    )


def printed(r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u_r, u_theta, u_z / z) exactly as printed in thesis eqs 3.26–3.28."""
    wall = 1.0 - np.exp(-C * (1.0 - r))
    s = r * r
    return (
        -(KAPPA / r) * np.sin(np.pi * s) * wall,
        (1.0 - np.exp(-V * s / 4.0) - np.exp(-C * (1.0 - r))) / r,
        2.0 * np.pi * KAPPA * np.cos(np.pi * s) * wall,
    )


RADII = np.linspace(1e-3, 1.0, 20001)


def test_profiles_match_regularised_formulas_in_r():
    prof = profiles(RADII)
    u_r, u_theta, z_prof = regularised(RADII)
    np.testing.assert_allclose(RADII * prof[:, 0], u_r, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(RADII * prof[:, 3], u_theta, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(prof[:, 6], z_prof, rtol=1e-12, atol=1e-15)


def test_deviation_from_printed_formulas_is_as_documented():
    prof = profiles(RADII)
    u_r, u_theta, z_prof = printed(RADII)
    assert np.abs(RADII * prof[:, 0] - u_r).max() < 1e-9
    assert np.abs(prof[:, 6] - z_prof).max() < 1.01 * 2.0 * np.pi * KAPPA * np.exp(-C)
    # the printed swirl carries -exp(-sqrt V)/r, singular on the axis; the rest is < 2.3e-6
    swirl = RADII * prof[:, 3] - u_theta
    assert np.abs(swirl - np.exp(-C) / RADII).max() < 2.3e-6
    assert np.abs(swirl[RADII >= 0.05]).max() < 5e-6


def test_boundary_conditions():
    (p, _, _, q, _, _, z_wall, _, _) = bv_profile(1.0, FLOW.params)
    assert p == 0.0 and q == 0.0 and z_wall == 0.0  # u_r(1) = 0, no slip u_theta(1) = u_z(1) = 0
    pts = np.array([[0.0, 0.0, 2.0], [0.3, 0.4, 0.0], [-0.6, 0.2, 0.0]])
    u = FLOW.velocity(pts)
    assert np.all(u[0, :2] == 0.0)  # u_r(0, z) = 0
    assert np.all(u[1:, 2] == 0.0)  # u_z(r, 0) = 0


@pytest.mark.parametrize("r", [0.0, 1e-9])
def test_axis_values_are_finite_and_regular(r):
    z = 1.5
    u, grad, lap = FLOW.sample(np.array([[r, 0.0, z]]))
    assert np.all(np.isfinite(u)) and np.all(np.isfinite(grad)) and np.all(np.isfinite(lap))
    p0, dp0, _, q0, dq0, _, z0, dz0, _ = bv_profile(0.0, FLOW.params)
    # on the axis: solid-body swirl Q = V/4 (1 - 1/cosh sqrt V), G = [[P, -Q, 0], [Q, P, 0], ..]
    assert q0 == pytest.approx(V / 4.0 * (1.0 - 1.0 / np.cosh(C)), rel=1e-14)
    assert p0 == pytest.approx(-np.pi * KAPPA * (1.0 - 1.0 / np.cosh(C)), rel=1e-14)
    expected_grad = np.array([[p0, -q0, 0.0], [q0, p0, 0.0], [0.0, 0.0, z0]])
    np.testing.assert_allclose(grad[0], expected_grad, rtol=0.0, atol=1e-6)
    np.testing.assert_allclose(lap[0, :2], [8.0 * r * dp0, 8.0 * r * dq0], rtol=0.0, atol=1e-6)
    assert lap[0, 2] == pytest.approx(4.0 * z * dz0, rel=1e-6)
    np.testing.assert_allclose(u[0], [r * p0, r * q0, z * z0], rtol=1e-6, atol=1e-20)


def test_axial_velocity_changes_sign_at_r_over_sqrt2():
    r_turn = 1.0 / np.sqrt(2.0)
    z_prof = profiles(np.array([r_turn - 1e-6, r_turn, r_turn + 1e-6]))[:, 6]
    assert z_prof[0] > 0.0 > z_prof[2]
    assert abs(z_prof[1]) < 1e-15
    assert np.all(profiles(np.linspace(0.0, 0.7, 50))[:, 6] > 0.0)
    assert np.all(profiles(np.linspace(0.71, 0.999, 50))[:, 6] < 0.0)


def test_divergence_residual_equals_its_analytic_expression():
    prof = profiles(RADII)
    s = RADII * RADII
    div = 2.0 * prof[:, 0] + 2.0 * s * prof[:, 1] + prof[:, 6]
    # div u = -2 kappa sin(pi s) w'(s)
    #       = kappa sqrt(V) sin(pi r^2) sinh(sqrt(V) r) / (r cosh(sqrt V))
    analytic = KAPPA * C * np.sin(np.pi * s) * np.sinh(C * RADII) / (RADII * np.cosh(C))
    np.testing.assert_allclose(div, analytic, rtol=1e-11, atol=1e-15)
    k = np.argmax(np.abs(div))
    assert div[k] == pytest.approx(0.11656, rel=1e-4)
    assert RADII[k] == pytest.approx(0.9376, abs=1e-3)
    r = RADII[::50]
    pts = np.column_stack([r, np.zeros_like(r), np.full_like(r, 2.0)])
    trace = np.trace(FLOW.gradient(pts), axis1=1, axis2=2)
    np.testing.assert_allclose(trace, analytic[::50], rtol=1e-11, atol=1e-14)


@pytest.mark.parametrize(
    "s_branch",
    [SMALL_U / np.pi, 4.0 * SMALL_U / V, 1.0 / V],
    ids=["sin-over-u", "expm1-over-u", "cosh-series"],
)
def test_profile_is_continuous_across_series_branches(s_branch):
    below = np.array(bv_profile(s_branch * (1.0 - 1e-13), FLOW.params))
    above = np.array(bv_profile(s_branch * (1.0 + 1e-13), FLOW.params))
    np.testing.assert_allclose(below, above, rtol=1e-11, atol=1e-12)


@pytest.mark.parametrize(("kappa", "vortex_reynolds"), [(0.0, 250.0), (0.05, -1.0)])
def test_rejects_unphysical_parameters(kappa, vortex_reynolds):
    with pytest.raises(ValueError):
        BidirectionalVortex(kappa, vortex_reynolds)

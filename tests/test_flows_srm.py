"""Solid rocket motor (thesis eqs 3.9–3.15), nondimensional (a, U_w)."""

import numpy as np
import pytest

from particle_sim.flows import SolidRocketMotor, srm_profile
from particle_sim.flows.series import SMALL_U
from particle_sim.flows.solid_rocket_motor import (
    S1_HALF_PI,
    S_HALF_PI,
    integral_s,
    integral_s1,
)

THETAS = np.linspace(0.0, 0.5 * np.pi, 41)


_NODES, _WEIGHTS = np.polynomial.legendre.leggauss(40)


def _gauss(integrand, theta: float) -> float:
    """int_0^theta integrand by 40-point Gauss–Legendre (exact to round-off: the integrands are
    analytic for |t| < pi)."""
    t = 0.5 * theta * (_NODES + 1.0)
    return 0.5 * theta * float(np.dot(_WEIGHTS, integrand(t)))


def quad_s(theta: float) -> float:
    return _gauss(lambda t: t / np.sin(t), theta)


def quad_s1(theta: float) -> float:
    return _gauss(lambda t: t * t / np.sin(t), theta)


def printed_velocity(r: float, z: float, eps: float, cos_coefficient: float):
    """(u_r, u_z) of eqs 3.11, 3.12 as printed, S and S1 by quadrature; `cos_coefficient` is the
    bracket multiplying 2 cos(theta) in eq. 3.12 (printed: 1 - 2/pi + B/pi)."""
    theta = 0.5 * np.pi * r * r
    a, b = quad_s(0.5 * np.pi), quad_s1(0.5 * np.pi)
    s, s1 = quad_s(theta), quad_s1(theta)
    x = s1 - 3.0 + theta * (1.0 + 6.0 / np.pi + a - s - 2.0 * b / np.pi)
    u_r = -np.sqrt(np.pi / (2.0 * theta)) * (
        np.sin(theta) + eps * (-3.0 + (3.0 + a - s) * np.sin(theta) - np.cos(theta) * x)
    )
    u_z = np.pi * z * (
        np.cos(theta) + eps * (-theta + 2.0 * cos_coefficient * np.cos(theta) + x * np.sin(theta))
    )
    return u_r, u_z


PRINTED_COS = 1.0 - 2.0 / np.pi + S1_HALF_PI / np.pi
CORRECTED_COS = 1.0 - 3.0 / np.pi + S1_HALF_PI / np.pi


def test_s_series_are_the_integrals_of_eqs_3_14_3_15():
    for theta in THETAS[1:]:
        assert integral_s(theta) == pytest.approx(quad_s(theta), rel=2e-15)
        assert integral_s1(theta) == pytest.approx(quad_s1(theta), rel=2e-15)
    assert S_HALF_PI == pytest.approx(1.8319311883544380, rel=1e-15)
    assert S1_HALF_PI == pytest.approx(quad_s1(0.5 * np.pi), rel=1e-15)


@pytest.mark.parametrize("eps", [0.001, 0.01])
def test_matches_eq_3_11_and_corrected_eq_3_12(eps):
    flow = SolidRocketMotor(eps)
    for r in [0.05, 0.3, 0.6, 0.9, 1.0]:
        u = flow.velocity(np.array([[r, 0.0, 2.0]]))[0]
        u_r, u_z = printed_velocity(r, 2.0, eps, CORRECTED_COS)
        assert u[0] == pytest.approx(u_r, rel=1e-13, abs=1e-15)
        assert u[2] == pytest.approx(u_z, rel=1e-12, abs=1e-13)


@pytest.mark.parametrize("eps", [0.0, 0.001, 0.01])
def test_boundary_conditions(eps):
    flow = SolidRocketMotor(eps)
    u = flow.velocity(np.array([[1.0, 0.0, 3.0], [0.0, -1.0, 7.0], [0.0, 0.0, 4.0]]))
    np.testing.assert_allclose(u[:2, 0:2], [[-1.0, 0.0], [0.0, 1.0]], rtol=0, atol=1e-15)
    np.testing.assert_allclose(u[:2, 2], 0.0, atol=1e-14)  # u_z(1, z) = 0
    assert np.all(u[2, :2] == 0.0)  # u_r(0, z) = 0


@pytest.mark.parametrize("eps", [0.0, 0.001, 0.01])
def test_continuity_holds_to_round_off(eps):
    s = np.linspace(0.0, 1.0, 2001)
    prof = np.array([srm_profile(si, np.array([eps])) for si in s])
    div = 2.0 * prof[:, 0] + 2.0 * s * prof[:, 1] + prof[:, 6]
    assert np.abs(div).max() < 2e-14
    rng = np.random.default_rng(5)
    pts = rng.uniform(-0.7, 0.7, (200, 3)) + [0.0, 0.0, 3.0]
    assert np.abs(np.trace(SolidRocketMotor(eps).gradient(pts), axis1=1, axis2=2)).max() < 5e-14


def test_printed_eq_3_12_violates_continuity_by_2_eps_cos_theta():
    eps, z = 0.01, 2.0
    flow = SolidRocketMotor(eps)
    for r in [1e-6, 0.2, 0.5, 0.8]:
        _, printed_uz = printed_velocity(r, z, eps, PRINTED_COS)
        g = flow.gradient(np.array([[r, 0.0, z]]))[0]
        # div of (our u_r, printed u_z) = our (zero) divergence + the u_z difference over z
        div_printed = np.trace(g) - g[2, 2] + printed_uz / z
        assert div_printed == pytest.approx(2.0 * eps * np.cos(0.5 * np.pi * r * r), rel=1e-10)


def test_taylor_culick_is_exact_at_eps_0_and_viscous_part_is_linear():
    r = np.array([0.0, 1e-9, 0.2, 0.5, 0.8, 1.0])
    pts = np.column_stack([r, np.zeros_like(r), np.full_like(r, 3.0)])
    theta = 0.5 * np.pi * r * r
    u0 = SolidRocketMotor(0.0).velocity(pts)
    np.testing.assert_allclose(u0[1:, 0], -np.sin(theta[1:]) / r[1:], rtol=1e-15, atol=1e-300)
    np.testing.assert_allclose(u0[:, 2], 3.0 * np.pi * np.cos(theta), rtol=1e-15, atol=1e-15)
    assert np.array_equal(SolidRocketMotor(0.5, flow="taylor_culick").velocity(pts), u0)
    slope = [(SolidRocketMotor(e).velocity(pts) - u0) / e for e in (1e-4, 1e-3, 1e-2)]
    np.testing.assert_allclose(slope[0], slope[2], rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(slope[1], slope[2], rtol=1e-9, atol=1e-10)


def _momentum_residual(flow: SolidRocketMotor, eps: float, pts: np.ndarray) -> np.ndarray:
    """R = (u . grad) u - eps lap u from the exact gradient and Laplacian."""
    u, grad, lap = flow.sample(pts)
    return np.einsum("nij,nj->ni", grad, u) - eps * lap


def _curl_6th_order(field, pts: np.ndarray, h: float = 1e-3) -> np.ndarray:
    """Curl of a vector field (N,3) -> (N,3) by 6th-order central differences."""
    weights = np.array([-1.0, 9.0, -45.0, 0.0, 45.0, -9.0, 1.0]) / (60.0 * h)
    jac = np.zeros((pts.shape[0], 3, 3))
    for j in range(3):
        for m, wt in zip(range(-3, 4), weights, strict=True):
            if wt != 0.0:
                step = np.zeros(3)
                step[j] = m * h
                jac[:, :, j] += wt * field(pts + step)
    return np.column_stack([
        jac[:, 2, 1] - jac[:, 1, 2], jac[:, 0, 2] - jac[:, 2, 0], jac[:, 1, 0] - jac[:, 0, 1]
    ])


MOMENTUM_POINTS = np.array([
    [0.3, 0.1, 2.0], [0.5, -0.3, 5.0], [0.2, 0.6, 10.0], [0.05, 0.02, 1.0], [0.9, 0.05, 3.0]
])


def test_momentum_residual_falls_like_eps_squared():
    """curl(u.grad u - eps lap u) = 0 is steady Navier–Stokes without the pressure; the O(eps)
    solution leaves an O(eps^2) residual, Taylor–Culick an O(eps) one."""
    viscous, inviscid = [], []
    for eps in (0.004, 0.002, 0.001):
        flow = SolidRocketMotor(eps)
        tc = SolidRocketMotor(0.0)
        viscous.append(np.linalg.norm(_curl_6th_order(
            lambda p, f=flow, e=eps: _momentum_residual(f, e, p), MOMENTUM_POINTS), axis=1))
        inviscid.append(np.linalg.norm(_curl_6th_order(
            lambda p, f=tc, e=eps: _momentum_residual(f, e, p), MOMENTUM_POINTS), axis=1))
    for k in (1, 2):
        np.testing.assert_allclose(viscous[k - 1] / viscous[k], 4.0, rtol=1e-5)
        np.testing.assert_allclose(inviscid[k - 1] / inviscid[k], 2.0, rtol=1e-5)
    np.testing.assert_allclose(viscous[2] / 0.001**2, [524.9, 1137.8, 1549.3, 50.05, 2036.1],
                               rtol=1e-3)
    assert np.all(viscous[2] < 0.05 * inviscid[2])


def test_profile_is_continuous_across_taylor_branch():
    prm = np.array([0.01])
    s_branch = SMALL_U / (0.5 * np.pi)
    below = np.array(srm_profile(s_branch * (1.0 - 1e-13), prm))
    above = np.array(srm_profile(s_branch * (1.0 + 1e-13), prm))
    np.testing.assert_allclose(below, above, rtol=1e-12, atol=1e-13)


def test_rejects_bad_arguments():
    with pytest.raises(ValueError):
        SolidRocketMotor(-1e-3)
    with pytest.raises(ValueError):
        SolidRocketMotor(1e-3, flow="inviscid")

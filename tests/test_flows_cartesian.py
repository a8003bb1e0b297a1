"""Cartesian assembly of the axisymmetric flows: gradient and Laplacian against finite
differences, Cartesian against cylindrical components, numba point functions against the numpy
API. All quantities nondimensional."""

import numpy as np
import pytest

from particle_sim.flows import (
    BidirectionalVortex,
    SolidRocketMotor,
    cartesian_sample,
    cartesian_velocity,
)

FLOWS = {
    "bv-reference": BidirectionalVortex(0.05, 250.0),
    "bv-low-V": BidirectionalVortex(0.1, 100.0),
    "srm-viscous": SolidRocketMotor(0.001),
    "srm-eps-0.01": SolidRocketMotor(0.01),
    "srm-taylor-culick": SolidRocketMotor(0.001, flow="taylor_culick"),
}


def chamber_points(n: int, seed: int) -> np.ndarray:
    """Random points r < 1, 0 < z < 5, with a share near the axis and near the wall."""
    rng = np.random.default_rng(seed)
    r = np.concatenate([
        rng.uniform(0.0, 0.99, n),
        rng.uniform(1e-4, 2e-2, n // 4),
        rng.uniform(0.97, 0.9995, n // 4),
    ])
    phi = rng.uniform(0.0, 2.0 * np.pi, r.size)
    z = rng.uniform(0.0, 5.0, r.size)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def central_jacobian(f, pts: np.ndarray, h: float) -> np.ndarray:
    """d f_i / d x_j by second-order central differences, f: (N,3) -> (N,3)."""
    jac = np.empty((pts.shape[0], 3, 3))
    for j in range(3):
        step = np.zeros(3)
        step[j] = h
        jac[:, :, j] = (f(pts + step) - f(pts - step)) / (2.0 * h)
    return jac


def laplacian_4th_order(f, pts: np.ndarray, h: float) -> np.ndarray:
    """Vector Laplacian of f by the 4th-order central second difference in each direction."""
    lap = np.zeros_like(pts)
    for j in range(3):
        step = np.zeros(3)
        step[j] = h
        lap = lap + (
            -f(pts + 2 * step) + 16.0 * f(pts + step) - 30.0 * f(pts)
            + 16.0 * f(pts - step) - f(pts - 2 * step)
        ) / (12.0 * h * h)
    return lap


@pytest.mark.parametrize("name", FLOWS)
def test_gradient_matches_central_differences(name):
    flow = FLOWS[name]
    pts = chamber_points(200, seed=1)
    exact = flow.gradient(pts)
    fd = central_jacobian(flow.velocity, pts, h=1e-5)
    scale = np.abs(exact).max()
    assert np.abs(fd - exact).max() < 2e-8 * scale


@pytest.mark.parametrize("name", FLOWS)
def test_laplacian_matches_4th_order_differences(name):
    flow = FLOWS[name]
    pts = chamber_points(200, seed=2)
    exact = flow.laplacian(pts)
    fd = laplacian_4th_order(flow.velocity, pts, h=1e-3)
    scale = np.abs(exact).max()
    assert np.abs(fd - exact).max() < 2e-8 * scale


@pytest.mark.parametrize("name", FLOWS)
def test_cartesian_field_matches_cylindrical_profiles(name):
    flow = FLOWS[name]
    pts = chamber_points(100, seed=3)
    x, y, z = pts.T
    r = np.hypot(x, y)
    u = flow.velocity(pts)
    u_r = (x * u[:, 0] + y * u[:, 1]) / r
    u_theta = (x * u[:, 1] - y * u[:, 0]) / r
    prof = np.array([flow.profile(si, flow.params) for si in r * r])
    np.testing.assert_allclose(u_r, r * prof[:, 0], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(u_theta, r * prof[:, 3], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(u[:, 2], z * prof[:, 6], rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("name", FLOWS)
def test_point_functions_agree_with_numpy_api(name):
    flow = FLOWS[name]
    pts = chamber_points(20, seed=4)
    u, grad, lap = flow.sample(pts)
    for k, (x, y, z) in enumerate(pts):
        prof = flow.profile(x * x + y * y, flow.params)
        out = np.array(cartesian_sample(x, y, z, prof))
        assert np.array_equal(out[:3], u[k])
        assert np.array_equal(out[3:12], grad[k].ravel())
        assert np.array_equal(out[12:], lap[k])
        assert np.array_equal(np.array(cartesian_velocity(x, y, z, prof)), u[k])


def test_points_must_be_n_by_3():
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        FLOWS["bv-reference"].velocity(np.zeros(3))

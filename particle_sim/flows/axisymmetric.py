"""Velocity, gradient and vector Laplacian of an axisymmetric flow given by profiles in s = r^2,
in Cartesian components or in the local cylindrical basis.

A flow is u_r = r P(s), u_theta = r Q(s), u_z = z Z(s) (nondimensional, lengths by the chamber
radius a), so that u_x = P x - Q y, u_y = P y + Q x, u_z = Z z with no 1/r anywhere. A profile
function returns the 9-tuple (P, P', P'', Q, Q', Q'', Z, Z', Z'') (derivatives in s) and the
functions here turn it into exact quantities, using d/dx = 2x d/ds, d/dy = 2y d/ds.

A sample is 15 floats, named by the slots below: the velocity, the gradient G[i][j] = du_i/dx_j
(row-major) and the vector Laplacian. `meridional_sample` gives the same tensors in the local
basis (e_r, e_theta, e_z) at (r, z): by axisymmetry they are the Cartesian ones at theta = 0,
where e_r = e_x and e_theta = e_y, so they carry the frame terms of the cylindrical forms
(G_r_theta = -u_theta / r, G_theta_theta = u_r / r, (lap u)_r = lap u_r - u_r / r^2, ...).
"""

from collections.abc import Callable

import numpy as np
from numba import njit

# Slots of a sample: velocity, gradient G[i][j] = du_i/dx_j (row-major), vector Laplacian.
UX, UY, UZ = 0, 1, 2
G_XX, G_XY, G_XZ, G_YX, G_YY, G_YZ, G_ZX, G_ZY, G_ZZ = range(3, 12)
LAP_X, LAP_Y, LAP_Z = 12, 13, 14
N_SAMPLE = 15


@njit(cache=True, fastmath=False)
def cartesian_velocity(x, y, z, prof):
    """(u_x, u_y, u_z) at (x, y, z) from the profile tuple evaluated at s = x^2 + y^2."""
    p = prof[0]
    q = prof[3]
    return p * x - q * y, p * y + q * x, prof[6] * z


@njit(cache=True, fastmath=False)
def cartesian_sample(x, y, z, prof):
    """Velocity, gradient G[i][j] = du_i/dx_j and vector Laplacian at (x, y, z): the 15 slots
    of the module docstring. The Laplacian of f(s) x is x (8 f' + 4 s f'') and that of z Z(s)
    is z (4 Z' + 4 s Z'').
    """
    p, dp, d2p, q, dq, d2q, zz, dz, d2z = prof
    s = x * x + y * y
    xx2 = 2.0 * x * x
    yy2 = 2.0 * y * y
    xy2 = 2.0 * x * y
    lap_p = 8.0 * dp + 4.0 * s * d2p
    lap_q = 8.0 * dq + 4.0 * s * d2q
    return (
        p * x - q * y,
        p * y + q * x,
        zz * z,
        p + xx2 * dp - xy2 * dq,
        xy2 * dp - q - yy2 * dq,
        0.0,
        xy2 * dp + q + xx2 * dq,
        p + yy2 * dp + xy2 * dq,
        0.0,
        2.0 * x * z * dz,
        2.0 * y * z * dz,
        zz,
        x * lap_p - y * lap_q,
        y * lap_p + x * lap_q,
        z * (4.0 * dz + 4.0 * s * d2z),
    )


@njit(cache=True, fastmath=False)
def meridional_sample(r, z, prof):
    """The sample of `cartesian_sample` in the local basis (e_r, e_theta, e_z) at radius r and
    height z: u_r, u_theta, u_z; G_rr = du_r/dr, G_r_theta = -u_theta / r, G_rz = du_r/dz,
    G_theta_r = du_theta/dr, G_theta_theta = u_r / r, ..., G_zz; the vector Laplacian
    (lap u_r - u_r / r^2, lap u_theta - u_theta / r^2, lap u_z). Regular at r = 0 (it is the
    Cartesian sample at (r, 0, z), written for y = 0)."""
    p, dp, d2p, q, dq, d2q, zz, dz, d2z = prof
    s = r * r
    return (
        p * r,
        q * r,
        zz * z,
        p + 2.0 * s * dp,
        -q,
        0.0,
        q + 2.0 * s * dq,
        p,
        0.0,
        2.0 * r * z * dz,
        0.0,
        zz,
        r * (8.0 * dp + 4.0 * s * d2p),
        r * (8.0 * dq + 4.0 * s * d2q),
        z * (4.0 * dz + 4.0 * s * d2z),
    )


@njit(cache=False, fastmath=False)
def sample_points(profile, prm, points):
    """(u (N,3), G (N,3,3), L (N,3)) at points (N,3) for a profile function and its parameters.

    Not cached on disk: numba cannot pickle the cache index of a function that takes another
    dispatcher as an argument ("underlying object has vanished" when the index is rewritten)."""
    n = points.shape[0]
    u = np.empty((n, 3))
    grad = np.empty((n, 3, 3))
    lap = np.empty((n, 3))
    for k in range(n):
        x = points[k, 0]
        y = points[k, 1]
        z = points[k, 2]
        out = cartesian_sample(x, y, z, profile(x * x + y * y, prm))
        for i in range(3):
            u[k, i] = out[UX + i]
            lap[k, i] = out[LAP_X + i]
            for j in range(3):
                grad[k, i, j] = out[G_XX + 3 * i + j]
    return u, grad, lap


class AxisymmetricFlow:
    """numpy face of a flow: subclasses set `kind`, `profile` (the njit profile function) and
    `params` (its float64 parameter array) in their constructor."""

    kind: str
    profile: Callable
    params: np.ndarray

    def sample(self, points) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Velocity (N,3), gradient (N,3,3) with G[n,i,j] = du_i/dx_j, and vector Laplacian (N,3)
        at nondimensional Cartesian points (N,3)."""
        pts = np.ascontiguousarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"points must have shape (N, 3), got {pts.shape}")
        return sample_points(self.profile, self.params, pts)

    def velocity(self, points) -> np.ndarray:
        """Velocity (N,3) at points (N,3), nondimensional."""
        return self.sample(points)[0]

    def gradient(self, points) -> np.ndarray:
        """Velocity-gradient tensor (N,3,3), G[n,i,j] = du_i/dx_j, nondimensional."""
        return self.sample(points)[1]

    def laplacian(self, points) -> np.ndarray:
        """Vector Laplacian of the velocity (N,3), nondimensional."""
        return self.sample(points)[2]

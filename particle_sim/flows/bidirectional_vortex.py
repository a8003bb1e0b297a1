"""Bidirectional vortex mean flow: Majdalani's uniformly valid solution, regularised on the axis.

Thesis eqs 3.26–3.29, nondimensional (lengths by the chamber radius a, velocities by the
injection velocity U), kappa the inflow parameter and V the vortex Reynolds number:

    u_r = -(kappa / r) sin(pi r^2) w(r),   u_z = 2 pi kappa z cos(pi r^2) w(r),
    u_theta = (1/r) (1 - exp(-V r^2 / 4)) w(r),   w(r) = 1 - cosh(sqrt(V) r) / cosh(sqrt(V)).

The printed wall factor 1 - exp(-sqrt(V)(1 - r)) is replaced by the even w above and the
printed swirl (1/r) [1 - exp(-V r^2/4) - exp(-sqrt(V)(1 - r))] by the product form, which is
regular on the axis; both differ from the print by < 3e-6 away from the axis (docs/FLOWS.md).
In s = r^2: P = -kappa w sin(pi s)/s, Q = w (1 - exp(-V s/4))/s, Z = 2 pi kappa w cos(pi s).
"""

from math import cos, exp, expm1, factorial, pi, sin, sqrt

import numpy as np
from numba import njit

from .axisymmetric import AxisymmetricFlow
from .series import horner, over_u_d2, sin_over_u_d2

_N_COSH = 14
_COSH_SQRT = np.array([1.0 / factorial(2 * n) for n in range(_N_COSH)])
"""cosh(sqrt(x)) in powers of x."""
_SINH_SQRT = np.array([1.0 / factorial(2 * n + 1) for n in range(_N_COSH)])
"""sinh(sqrt(x)) / sqrt(x) in powers of x."""
_SINH_SQRT_D = np.array([2.0 * (n + 1) / factorial(2 * n + 3) for n in range(_N_COSH)])
"""(y cosh(y) - sinh(y)) / y^3 in powers of x = y^2."""
_EXPM1_OVER_U = np.array([(-1.0) ** n / factorial(n + 1) for n in range(24)])
"""(1 - exp(-u)) / u in powers of u."""


@njit(cache=True, fastmath=False)
def _wall_factor_d2(s, vortex_reynolds):
    """h = cosh(sqrt(V s)) / cosh(sqrt(V)) and dh/ds, d2h/ds2 (w = 1 - h), overflow-free."""
    c = sqrt(vortex_reynolds)
    y = c * sqrt(s)
    denom = 1.0 + exp(-2.0 * c)
    v2 = 0.5 * vortex_reynolds
    if y < 1.0:
        inv_cosh = 2.0 * exp(-c) / denom
        x = y * y
        return (
            inv_cosh * horner(_COSH_SQRT, x),
            v2 * inv_cosh * horner(_SINH_SQRT, x),
            v2 * v2 * inv_cosh * horner(_SINH_SQRT_D, x),
        )
    ep = exp(y - c)
    em = exp(-y - c)
    ch = (ep + em) / denom
    sh = (ep - em) / denom
    return ch, v2 * sh / y, v2 * v2 * (y * ch - sh) / (y * y * y)


@njit(cache=True, fastmath=False)
def bv_profile(s, prm):
    """(P, P', P'', Q, Q', Q'', Z, Z', Z'') at s = r^2 for prm = [kappa, V] (eqs 3.26–3.28,
    regularised)."""
    kappa = prm[0]
    vortex_reynolds = prm[1]
    h, dh, d2h = _wall_factor_d2(s, vortex_reynolds)
    w = 1.0 - h
    sn, dsn, d2sn = sin_over_u_d2(pi * s)
    sn *= pi
    dsn *= pi * pi
    d2sn *= pi * pi * pi
    a = 0.25 * vortex_reynolds
    u = a * s
    e = exp(-u)
    q, dq, d2q = over_u_d2(u, -expm1(-u), e, -e, _EXPM1_OVER_U)
    q *= a
    dq *= a * a
    d2q *= a * a * a
    ps = pi * s
    cz = cos(ps)
    dcz = -pi * sin(ps)
    d2cz = -pi * pi * cz
    k2 = 2.0 * pi * kappa
    return (
        -kappa * sn * w,
        -kappa * (dsn * w - sn * dh),
        -kappa * (d2sn * w - 2.0 * dsn * dh - sn * d2h),
        q * w,
        dq * w - q * dh,
        d2q * w - 2.0 * dq * dh - q * d2h,
        k2 * cz * w,
        k2 * (dcz * w - cz * dh),
        k2 * (d2cz * w - 2.0 * dcz * dh - cz * d2h),
    )


class BidirectionalVortex(AxisymmetricFlow):
    """BV chamber flow, nondimensional (a, U): inflow parameter `kappa` (eq. 3.25) and vortex
    Reynolds number `vortex_reynolds` V = 2 pi kappa Re (eq. 3.29)."""

    kind = "bv"

    def __init__(self, kappa: float, vortex_reynolds: float):
        if not kappa > 0.0:
            raise ValueError(f"kappa must be > 0, got {kappa}")
        if not vortex_reynolds > 0.0:
            raise ValueError(f"vortex_reynolds must be > 0, got {vortex_reynolds}")
        self.kappa = float(kappa)
        self.vortex_reynolds = float(vortex_reynolds)
        self.profile = bv_profile
        self.params = np.array([self.kappa, self.vortex_reynolds])

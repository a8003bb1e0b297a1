"""Cancellation-free evaluation helpers shared by the flow profiles (numba point functions).

Power series are stored as float64 coefficient arrays in ascending order (computed once at import)
and evaluated by Horner's rule; numba freezes the module-level arrays into the compiled code.
"""

from math import cos, factorial, sin

import numpy as np
from numba import njit


def taylor_sin_over_u(degree: int) -> np.ndarray:
    """Coefficients of sin(u)/u in powers of u, up to `degree`."""
    c = np.zeros(degree + 1)
    for n in range(0, degree + 1, 2):
        c[n] = (-1) ** (n // 2) / factorial(n + 1)
    return c


SIN_OVER_U = taylor_sin_over_u(24)
"""sin(u)/u; the Taylor branch is used for u < SMALL_U (truncation < 1e-30 there)."""

SMALL_U = 0.25
"""Below this argument a ratio g(u)/u and its derivatives come from the Taylor series: the closed
forms lose digits as 1/u^2 (about 1e-14 relative at 0.25)."""


@njit(cache=True, fastmath=False)
def horner(coef, x):
    """Value of the polynomial sum_k coef[k] x^k."""
    p = 0.0
    for k in range(coef.shape[0] - 1, -1, -1):
        p = p * x + coef[k]
    return p


@njit(cache=True, fastmath=False)
def horner_d2(coef, x):
    """Value, first and second derivative of the polynomial sum_k coef[k] x^k."""
    p = 0.0
    dp = 0.0
    d2p = 0.0
    for k in range(coef.shape[0] - 1, -1, -1):
        d2p = d2p * x + 2.0 * dp
        dp = dp * x + p
        p = p * x + coef[k]
    return p, dp, d2p


@njit(cache=True, fastmath=False)
def over_u_d2(u, g, dg, d2g, taylor):
    """f = g(u)/u with f' and f'' for g(0) = 0, from g, g', g'' (closed form) or, for
    u < SMALL_U, from the Taylor coefficients `taylor` of f itself."""
    if u < SMALL_U:
        return horner_d2(taylor, u)
    f = g / u
    df = (dg - f) / u
    return f, df, (d2g - 2.0 * df) / u


@njit(cache=True, fastmath=False)
def sin_over_u_d2(u):
    """sin(u)/u and its first two u-derivatives, regular at u = 0."""
    su = sin(u)
    cu = cos(u)
    return over_u_d2(u, su, cu, -su, SIN_OVER_U)

"""Solid rocket motor mean flow: viscous Majdalani–Akiki solution, Taylor–Culick at eps = 0.

Thesis eqs 3.9–3.15, nondimensional (lengths by the chamber radius a, velocities by the wall
injection velocity U_w, eps = nu / (a U_w)). With theta = pi r^2 / 2 = pi s / 2,

    u_r = -F(theta) / r,   u_z = pi z F'(theta),   F = sin(theta) + eps F1(theta),
    F1 = -3 + (3 + A - S) sin(theta) - cos(theta) [S1 - 3 + theta C],
    C = 1 + 6/pi + A - S - 2B/pi,  A = S(pi/2),  B = S1(pi/2),

so P = u_r / r = -(pi/2) F/theta, Z = pi F', Q = 0 and d/ds = (pi/2) d/dtheta. F1' carries the
coefficient 2 (1 - 3/pi + B/pi) of cos(theta) that continuity requires; the printed eq. 3.12 has
2 (1 - 2/pi + B/pi) (see docs/FLOWS.md).
"""

from math import cos, factorial, pi, sin

import numpy as np
from numba import njit
from numpy.polynomial import polynomial as npoly
from scipy.special import zeta

from .axisymmetric import AxisymmetricFlow
from .series import horner, over_u_d2, sin_over_u_d2, taylor_sin_over_u

N_TERMS = 40
"""Terms of the S, S1 series (eqs 3.14, 3.15); they converge like (theta/pi)^(2k), so 40 terms
give round-off accuracy for theta <= 1.9 (r <= 1.1): the chamber and a little past its wall."""


def _series_s_s1(n_terms: int) -> tuple[np.ndarray, np.ndarray]:
    """Coefficients in theta^2 of S(theta)/theta and S1(theta)/theta^2 (eqs 3.14, 3.15), from
    t/sin t = 1 + sum_k 2 (1 - 2^(1-2k)) zeta(2k) / pi^(2k) t^(2k)."""
    k = np.arange(1, n_terms)
    t_over_sin = 2.0 * (1.0 - 2.0 ** (1 - 2 * k)) * zeta(2 * k) / pi ** (2 * k)
    s_coef = np.concatenate(([1.0], t_over_sin / (2 * k + 1)))
    s1_coef = np.concatenate(([0.5], t_over_sin / (2 * k + 2)))
    return s_coef, s1_coef


_S_COEF, _S1_COEF = _series_s_s1(N_TERMS)


@njit(cache=True, fastmath=False)
def integral_s(theta):
    """S(theta) = int_0^theta t / sin(t) dt (eq. 3.14)."""
    return theta * horner(_S_COEF, theta * theta)


@njit(cache=True, fastmath=False)
def integral_s1(theta):
    """S1(theta) = int_0^theta t^2 / sin(t) dt (eq. 3.15)."""
    return theta * theta * horner(_S1_COEF, theta * theta)


S_HALF_PI = float(integral_s(0.5 * pi))
"""A = S(pi/2)."""
S1_HALF_PI = float(integral_s1(0.5 * pi))
"""B = S1(pi/2)."""
_C0 = 1.0 + 6.0 / pi + S_HALF_PI - 2.0 * S1_HALF_PI / pi
_K = 2.0 * (1.0 - 3.0 / pi + S1_HALF_PI / pi)


def _taylor_f1_over_theta(degree: int) -> np.ndarray:
    """Taylor coefficients of F1(theta)/theta, by series arithmetic on sin, cos, S and S1."""
    n = degree + 2
    sin_c = np.zeros(n)
    sin_c[1:] = taylor_sin_over_u(n - 2)
    cos_c = np.array([(-1) ** (m // 2) / factorial(m) if m % 2 == 0 else 0.0 for m in range(n)])
    s_c = np.zeros(n)
    s_c[1::2] = _S_COEF[: len(s_c[1::2])]
    s1_c = np.zeros(n)
    s1_c[2::2] = _S1_COEF[: len(s1_c[2::2])]
    theta = np.array([0.0, 1.0])
    x = npoly.polyadd(npoly.polysub(s1_c, [3.0]), npoly.polymul(theta, npoly.polysub([_C0], s_c)))
    f1 = npoly.polysub(
        npoly.polymul(npoly.polysub([3.0 + S_HALF_PI], s_c), sin_c), npoly.polymul(cos_c, x)
    )
    f1 = npoly.polysub(f1, [3.0])[:n]
    assert abs(f1[0]) < 1e-14, "F1(0) must vanish"
    return np.ascontiguousarray(f1[1 : degree + 2])


_F1_OVER_THETA = _taylor_f1_over_theta(24)


@njit(cache=True, fastmath=False)
def srm_profile(s, prm):
    """(P, P', P'', Q, Q', Q'', Z, Z', Z'') at s = r^2 for prm = [eps] (eqs 3.9–3.13)."""
    eps = prm[0]
    theta = 0.5 * pi * s
    st = sin(theta)
    ct = cos(theta)
    g, dg, d2g = sin_over_u_d2(theta)
    df = ct
    d2f = -st
    d3f = -ct
    if eps != 0.0:
        s_theta = integral_s(theta)
        c = _C0 - s_theta
        x = integral_s1(theta) - 3.0 + theta * c
        f1 = -3.0 + (3.0 + S_HALF_PI - s_theta) * st - ct * x
        df1 = -theta + _K * ct + st * x
        d2f1 = -1.0 - _K * st + ct * x + c * st
        d3f1 = -_K * ct - st * x + 2.0 * c * ct - theta
        g1, dg1, d2g1 = over_u_d2(theta, f1, df1, d2f1, _F1_OVER_THETA)
        g += eps * g1
        dg += eps * dg1
        d2g += eps * d2g1
        df += eps * df1
        d2f += eps * d2f1
        d3f += eps * d3f1
    h = 0.5 * pi
    return (
        -h * g, -h * h * dg, -h * h * h * d2g,
        0.0, 0.0, 0.0,
        pi * df, pi * h * d2f, pi * h * h * d3f,
    )


class SolidRocketMotor(AxisymmetricFlow):
    """SRM chamber flow, nondimensional (a, U_w). `epsilon` = nu / (a U_w); with
    flow='taylor_culick' the inviscid Taylor–Culick flow (eps = 0) is used whatever `epsilon`."""

    kind = "srm"

    def __init__(self, epsilon: float, flow: str = "viscous"):
        if flow not in ("viscous", "taylor_culick"):
            raise ValueError(f"flow must be 'viscous' or 'taylor_culick', got {flow!r}")
        if not epsilon >= 0.0:
            raise ValueError(f"epsilon must be >= 0, got {epsilon}")
        self.epsilon = float(epsilon)
        self.flow = flow
        self.profile = srm_profile
        self.params = np.array([self.epsilon if flow == "viscous" else 0.0])

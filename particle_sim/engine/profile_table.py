"""Tabulated flow profiles for the hot loop: quintic Hermite interpolation in s = r^2.

A flow is three profiles P(s), Q(s), Z(s) (`flows.axisymmetric`) of one variable. The engine
evaluates them millions of times per second, and the exact forms cost several transcendental
functions each. Tabulating P, Q, Z and their first two s-derivatives (from the exact profile) at
`N_INTERVALS` + 1 nodes on [0, S_MAX] and interpolating each interval with the quintic Hermite
polynomial that matches value, first and second derivative at both ends gives a C^2 profile
whose value and derivatives agree with the exact ones to ~1e-12 (tested); outside the table
(s > S_MAX, only reached by stage positions beyond the wall) the exact profile is used.
"""

from __future__ import annotations

import numpy as np

from ..kernel_cache import tracer_jit

S_MAX = 1.21  # (1.1 a)^2
N_INTERVALS = 4096


def tabulate(profile, prm: np.ndarray) -> np.ndarray:
    """Polynomial coefficients (N_INTERVALS, 3, 6) in t in [0, 1] per interval, for P, Q, Z."""
    h = S_MAX / N_INTERVALS
    nodes = np.array([profile(s, prm) for s in np.linspace(0.0, S_MAX, N_INTERVALS + 1)])
    nodes = nodes.reshape(-1, 3, 3)  # node, profile, derivative order
    p0, p1 = nodes[:-1, :, 0], nodes[1:, :, 0]
    v0, v1 = h * nodes[:-1, :, 1], h * nodes[1:, :, 1]
    a0, a1 = h * h * nodes[:-1, :, 2], h * h * nodes[1:, :, 2]
    dp = p1 - p0
    coef = np.empty((N_INTERVALS, 3, 6))
    coef[..., 0] = p0
    coef[..., 1] = v0
    coef[..., 2] = 0.5 * a0
    coef[..., 3] = 10.0 * dp - 6.0 * v0 - 4.0 * v1 - 1.5 * a0 + 0.5 * a1
    coef[..., 4] = -15.0 * dp + 8.0 * v0 + 7.0 * v1 + 1.5 * a0 - a1
    coef[..., 5] = 6.0 * dp - 3.0 * (v0 + v1) - 0.5 * (a0 - a1)
    return coef


@tracer_jit
def _quintic(c, k, j, t, inv_h):
    """Value, d/ds and d2/ds2 of profile j in interval k at local coordinate t."""
    c0, c1, c2 = c[k, j, 0], c[k, j, 1], c[k, j, 2]
    c3, c4, c5 = c[k, j, 3], c[k, j, 4], c[k, j, 5]
    f = c0 + t * (c1 + t * (c2 + t * (c3 + t * (c4 + t * c5))))
    df = c1 + t * (2.0 * c2 + t * (3.0 * c3 + t * (4.0 * c4 + t * 5.0 * c5)))
    d2f = 2.0 * c2 + t * (6.0 * c3 + t * (12.0 * c4 + t * 20.0 * c5))
    return f, df * inv_h, d2f * inv_h * inv_h


# Inlined into its callers (the gas sample of every stage; 71 calls in the advance kernel):
# the same bits, 2-5 % a tick (bench/engine_ab.py, BENCHMARKS.md), the first compile as
# long as before.
@tracer_jit(forceinline=True)
def table_profile(coef, s):
    """(P, P', P'', Q, Q', Q'', Z, Z', Z'') at s in [0, S_MAX] from the table."""
    inv_h = N_INTERVALS / S_MAX
    u = s * inv_h
    k = min(int(u), N_INTERVALS - 1)
    t = u - k
    p = _quintic(coef, k, 0, t, inv_h)
    q = _quintic(coef, k, 1, t, inv_h)
    z = _quintic(coef, k, 2, t, inv_h)
    return p[0], p[1], p[2], q[0], q[1], q[2], z[0], z[1], z[2]


@tracer_jit
def table_values(coef, s):
    """(P, 0, 0, Q, 0, 0, Z, 0, 0) at s in [0, S_MAX]: the values only, in the profile-tuple
    layout, for velocity-only evaluations."""
    u = s * (N_INTERVALS / S_MAX)
    k = min(int(u), N_INTERVALS - 1)
    t = u - k
    p = coef[k, 0, 0] + t * (coef[k, 0, 1] + t * (coef[k, 0, 2] + t * (
        coef[k, 0, 3] + t * (coef[k, 0, 4] + t * coef[k, 0, 5]))))
    q = coef[k, 1, 0] + t * (coef[k, 1, 1] + t * (coef[k, 1, 2] + t * (
        coef[k, 1, 3] + t * (coef[k, 1, 4] + t * coef[k, 1, 5]))))
    w = coef[k, 2, 0] + t * (coef[k, 2, 1] + t * (coef[k, 2, 2] + t * (
        coef[k, 2, 3] + t * (coef[k, 2, 4] + t * coef[k, 2, 5]))))
    return p, 0.0, 0.0, q, 0.0, 0.0, w, 0.0, 0.0

"""The particle integrator: exponential RK4 (Cox–Matthews ETDRK4) in Cartesian coordinates.

Each particle obeys x' = v, v' = lambda (u(x) - v) + a(x, v), lambda = f / tau_eff (drag,
thesis eq. 2.20; a: the other forces of chapter 2, `physics.forces`). Over one step lambda is
frozen at its start value lambda_n and the system is split into the linear part
L = [[0, 1], [0, -lambda_n]] (per component) and the remainder
N = (0, lambda_n u(x) + (lambda(x, v) - lambda_n)(u - v) + a(x, v)). The linear part is integrated
exactly through the matrix functions phi_k(hL), which for this upper-triangular block are

    phi_k(hL) = [[1/k!, h phi_{k+1}(z)], [0, phi_k(z)]],   z = -lambda_n h,

so a particle of any response time tau_p is stable at any step, the stiff limit v -> u is reached
exactly, and for lambda h -> 0 the scheme is an ordinary fourth-order Runge–Kutta method (Cox &
Matthews 2002, J. Comput. Phys. 176). The step of each particle is bounded by `max_step` and by
`step_fraction / |grad u|` (the local flow time), so every particle takes its own substeps within
one call; particles are independent (one-way coupling), so the loop runs in parallel and the
result does not depend on the thread count.

Boundary crossings (wall r = r_wall = wall_radius_ratio a, less D/2 for surface contact;
headwall z = 0; exit z = L) are located inside the step where they occur: the step length to
the crossing is found by regula falsi on the boundary function, re-integrating from the step's
start, so an event's position carries the integrator's accuracy rather than the step's. A step
whose result is not finite, or whose crossing cannot be put on the boundary (a step far too
large, carrying the stages out of the chamber), is halved and retried; a particle that still
fails, or starts with a non-finite state or a non-positive size or density, leaves as INVALID.

The gas is read from `profile_table` (the exact profiles, interpolated to ~1e-12).

All arrays SI: state (6, n) rows x, y, z (m), vx, vy, vz (m/s).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from ..flows.axisymmetric import cartesian_sample, cartesian_velocity
from ..flows.bidirectional_vortex import bv_profile
from ..flows.solid_rocket_motor import srm_profile
from ..physics.forces import (
    GRAVITY,
    GX,
    GY,
    GZ,
    drag_rate,
    other_acceleration,
    particle_coefficients,
)
from .profile_table import S_MAX, table_profile, table_values

ALIVE, WALL, HEADWALL, EXIT, INVALID = 0, 1, 2, 3, 4
KIND_BV, KIND_SRM = 0, 1

_INV_FACTORIAL = 1.0 / np.array([math.factorial(k) for k in range(21)], dtype=np.float64)

# Layout of the geometry/step array `g`.
RADIUS, VELOCITY, LENGTH, SURFACE_CONTACT, MAX_STEP, STEP_FRACTION, FULL_FORCES, WALL_RADIUS = \
    range(8)
N_GEOMETRY = 8
MAX_HALVINGS = 40  # a step is halved at most this often before the particle is INVALID


@njit(cache=True)
def _profile(kind, prm, tab, s):
    """The flow profiles at s = r^2: interpolated inside the table, exact beyond it."""
    if s < S_MAX:
        return table_profile(tab, s)
    if kind == KIND_BV:
        return bv_profile(s, prm)
    return srm_profile(s, prm)


@njit(cache=True)
def flow_sample(kind, prm, tab, g, x, y, z):
    """Gas velocity (m/s), gradient (1/s, row-major) and Laplacian (1/(m s)) at a point (m)."""
    a = g[RADIUS]
    xs, ys, zs = x / a, y / a, z / a
    smp = cartesian_sample(xs, ys, zs, _profile(kind, prm, tab, xs * xs + ys * ys))
    u = g[VELOCITY]
    ga = u / a
    la = ga / a
    return (smp[0] * u, smp[1] * u, smp[2] * u,
            smp[3] * ga, smp[4] * ga, smp[5] * ga, smp[6] * ga, smp[7] * ga, smp[8] * ga,
            smp[9] * ga, smp[10] * ga, smp[11] * ga,
            smp[12] * la, smp[13] * la, smp[14] * la)


@njit(cache=True)
def flow_velocity(kind, prm, tab, g, x, y, z):
    """Gas velocity (m/s) at a point (m)."""
    a = g[RADIUS]
    xs, ys, zs = x / a, y / a, z / a
    s = xs * xs + ys * ys
    prof = table_values(tab, s) if s < S_MAX else _profile(kind, prm, tab, s)
    ux, uy, uz = cartesian_velocity(xs, ys, zs, prof)
    u = g[VELOCITY]
    return ux * u, uy * u, uz * u


@njit(cache=True)
def _phi(z):
    """(e^z, phi_1(z), phi_2(z), phi_3(z), phi_4(z)), phi_k(z) = sum_j z^j / (j + k)!."""
    if abs(z) < 1.0:
        p4 = 0.0
        for j in range(16, -1, -1):
            p4 = p4 * z + _INV_FACTORIAL[j + 4]
        p3 = 1.0 / 6.0 + z * p4
        p2 = 0.5 + z * p3
        p1 = 1.0 + z * p2
        return 1.0 + z * p1, p1, p2, p3, p4
    e = math.exp(z)
    p1 = (e - 1.0) / z
    p2 = (p1 - 1.0) / z
    p3 = (p2 - 0.5) / z
    p4 = (p3 - 1.0 / 6.0) / z
    return e, p1, p2, p3, p4


@njit(cache=True)
def _sample(kind, prm, tab, g, x, y, z):
    """The gas at a point as the remainder needs it: the full sample (u, G, lap u) when a force
    or the step bound needs the gradient, else the velocity with zeros."""
    if g[FULL_FORCES] != 0.0 or g[STEP_FRACTION] > 0.0:
        return flow_sample(kind, prm, tab, g, x, y, z)
    ux, uy, uz = flow_velocity(kind, prm, tab, g, x, y, z)
    return (ux, uy, uz, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@njit(cache=True)
def _remainder_at(smp, g, coef, c, lam, blend, vx, vy, vz):
    """N of the module docstring (m/s^2) for the gas sample `smp` at the particle. The
    slip-dependent terms (drag factor, Saffman) see the slip blend * (u - v) + (1 - blend) * w_eq,
    w_eq the asymptotic equilibrium slip of a stiff particle (see `etd_step`)."""
    ux, uy, uz = smp[0], smp[1], smp[2]
    if g[FULL_FORCES] == 0.0:  # Stokes drag and gravity only: nothing depends on the slip
        k = coef[4] * c[GRAVITY]
        return lam * ux + k * c[GX], lam * uy + k * c[GY], lam * uz + k * c[GZ]
    wx, wy, wz = ux - vx, uy - vy, uz - vz
    mx, my, mz = _slip_seen(smp, g, coef, c, lam, blend, vx, vy, vz)
    ax, ay, az = other_acceleration(coef, c, smp, mx, my, mz)
    dl = drag_rate(coef, c, mx, my, mz) - lam
    return lam * ux + dl * wx + ax, lam * uy + dl * wy + ay, lam * uz + dl * wz + az


@njit(cache=True)
def _slip_seen(smp, g, coef, c, lam, blend, vx, vy, vz):
    """The slip (m/s) the slip-dependent terms see: blend * (u - v) + (1 - blend) * w_eq."""
    wx, wy, wz = smp[0] - vx, smp[1] - vy, smp[2] - vz
    if blend >= 1.0:
        return wx, wy, wz
    ux, uy, uz = smp[0], smp[1], smp[2]
    k_fluid = 1.0 - coef[3]
    k_grav = coef[4] * c[GRAVITY]
    ex = (k_fluid * (smp[3] * ux + smp[4] * uy + smp[5] * uz) - coef[2] * smp[12]
          - k_grav * c[GX]) / lam
    ey = (k_fluid * (smp[6] * ux + smp[7] * uy + smp[8] * uz) - coef[2] * smp[13]
          - k_grav * c[GY]) / lam
    ez = (k_fluid * (smp[9] * ux + smp[10] * uy + smp[11] * uz) - coef[2] * smp[14]
          - k_grav * c[GZ]) / lam
    return (blend * wx + (1.0 - blend) * ex, blend * wy + (1.0 - blend) * ey,
            blend * wz + (1.0 - blend) * ez)


@njit(cache=True)
def _blend(lam, h):
    """1 / (1 + (lam h / 2)^8): 1 for a non-stiff particle, 0 for a stiff one."""
    q2 = 0.25 * (lam * h) ** 2
    q4 = q2 * q2
    return 1.0 / (1.0 + q4 * q4)


@njit(cache=True)
def _remainder(kind, prm, tab, g, coef, c, lam, blend, x, y, z, vx, vy, vz):
    """N at the state (x, v): the gas sampled at x."""
    if g[FULL_FORCES] == 0.0:  # as _remainder_at, without building a full sample
        ux, uy, uz = flow_velocity(kind, prm, tab, g, x, y, z)
        k = coef[4] * c[GRAVITY]
        return lam * ux + k * c[GX], lam * uy + k * c[GY], lam * uz + k * c[GZ]
    return _remainder_at(flow_sample(kind, prm, tab, g, x, y, z), g, coef, c, lam, blend,
                         vx, vy, vz)


@njit(cache=True)
def etd_step(kind, prm, tab, g, coef, c, lam, h, smp0, x, y, z, vx, vy, vz):
    """One ETDRK4 step of length h (s) from (x, v), where the gas sample is `smp0`; lam (1/s)
    is the drag rate there.

    The explicit slip-dependent terms (the drag-factor correction (lambda(u - v) - lam)(u - v)
    and Saffman lift) are fourth-order accurate when lam h is small. For a stiff particle
    (lam h >> 1) the stage slips are not accurate to the O(1/lam) equilibrium slip, and these
    terms (the Schiller–Naumann factor is not smooth at zero slip) then drive the slip to a wrong
    value. They are therefore evaluated at the slip blend * (u - v) + (1 - blend) * w_eq,
    blend = 1 / (1 + (lam h / 2)^8), where w_eq = (Du/Dt - a_other) / lam is the equilibrium
    slip of a stiff particle at the stage's position (first order in 1/lam).
    """
    blend = _blend(lam, h)
    e2, a1, a2, _, _ = _phi(-0.5 * lam * h)
    e1, p1, p2, p3, p4 = _phi(-lam * h)
    hh = 0.5 * h
    cx, cv = hh * hh * a2, hh * a1  # half-step weights of N in x and v
    n1x, n1y, n1z = _remainder_at(smp0, g, coef, c, lam, blend, vx, vy, vz)
    bx, by, bz = x + hh * a1 * vx, y + hh * a1 * vy, z + hh * a1 * vz
    xa, ya, za = bx + cx * n1x, by + cx * n1y, bz + cx * n1z
    vax, vay, vaz = e2 * vx + cv * n1x, e2 * vy + cv * n1y, e2 * vz + cv * n1z
    n2x, n2y, n2z = _remainder(kind, prm, tab, g, coef, c, lam, blend, xa, ya, za, vax, vay, vaz)
    n3x, n3y, n3z = _remainder(kind, prm, tab, g, coef, c, lam, blend,
                               bx + cx * n2x, by + cx * n2y, bz + cx * n2z,
                               e2 * vx + cv * n2x, e2 * vy + cv * n2y, e2 * vz + cv * n2z)
    mx, my, mz = 2.0 * n3x - n1x, 2.0 * n3y - n1y, 2.0 * n3z - n1z
    n4x, n4y, n4z = _remainder(kind, prm, tab, g, coef, c, lam, blend,
                               xa + hh * a1 * vax + cx * mx, ya + hh * a1 * vay + cx * my,
                               za + hh * a1 * vaz + cx * mz,
                               e2 * vax + cv * mx, e2 * vay + cv * my, e2 * vaz + cv * mz)
    w1x, w23x, w4x = p2 - 3.0 * p3 + 4.0 * p4, 2.0 * (p3 - 2.0 * p4), 4.0 * p4 - p3
    w1v, w23v, w4v = p1 - 3.0 * p2 + 4.0 * p3, 2.0 * (p2 - 2.0 * p3), 4.0 * p3 - p2
    hx = h * h
    return (x + h * p1 * vx + hx * (w1x * n1x + w23x * (n2x + n3x) + w4x * n4x),
            y + h * p1 * vy + hx * (w1x * n1y + w23x * (n2y + n3y) + w4x * n4y),
            z + h * p1 * vz + hx * (w1x * n1z + w23x * (n2z + n3z) + w4x * n4z),
            e1 * vx + h * (w1v * n1x + w23v * (n2x + n3x) + w4v * n4x),
            e1 * vy + h * (w1v * n1y + w23v * (n2y + n3y) + w4v * n4y),
            e1 * vz + h * (w1v * n1z + w23v * (n2z + n3z) + w4v * n4z))


@njit(cache=True)
def _step_from(kind, prm, tab, g, coef, c, lam, h, smp0, s):
    """etd_step from the state s (x, y, z, vx, vy, vz) with its gas sample smp0."""
    return etd_step(kind, prm, tab, g, coef, c, lam, h, smp0, s[0], s[1], s[2], s[3], s[4], s[5])


@njit(cache=True)
def _boundary(which, x, y, z, r_wall, length):
    """Signed distance-like boundary function, < 0 inside: wall (r^2 - r_w^2), headwall, exit."""
    if which == WALL:
        return x * x + y * y - r_wall * r_wall
    if which == HEADWALL:
        return -z
    return z - length


@njit(cache=True)
def _crossed(x, y, z, r_wall, length):
    """The first boundary (WALL, HEADWALL, EXIT) the point is beyond, or ALIVE."""
    if x * x + y * y >= r_wall * r_wall:
        return WALL
    if z <= 0.0:
        return HEADWALL
    if z >= length:
        return EXIT
    return ALIVE


@njit(cache=True)
def _locate(kind, prm, tab, g, coef, c, lam, h, smp0, s0, which, r_wall, length):
    """Step length in (0, h] to the crossing of boundary `which` (regula falsi, Illinois)."""
    lo, hi = 0.0, h
    f_lo = _boundary(which, s0[0], s0[1], s0[2], r_wall, length)
    e = _step_from(kind, prm, tab, g, coef, c, lam, h, smp0, s0)
    f_hi = _boundary(which, e[0], e[1], e[2], r_wall, length)
    side = 0
    for _ in range(60):
        if f_hi == f_lo:
            break
        mid = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
        if not (lo < mid < hi):
            mid = 0.5 * (lo + hi)
        e = _step_from(kind, prm, tab, g, coef, c, lam, mid, smp0, s0)
        f_mid = _boundary(which, e[0], e[1], e[2], r_wall, length)
        if f_mid >= 0.0:
            hi, f_hi = mid, f_mid
            if side == 1:
                f_lo *= 0.5
            side = 1
        else:
            lo, f_lo = mid, f_mid
            if side == -1:
                f_hi *= 0.5
            side = -1
        if hi - lo <= 1e-13 * h:
            break
    return hi


@njit(cache=True)
def _step_length(g, smp, remaining):
    """The step (s): max_step, the time left, and step_fraction / |grad u| at the sample."""
    h = min(g[MAX_STEP], remaining)
    if g[STEP_FRACTION] > 0.0:
        norm2 = 0.0
        for k in range(3, 12):
            norm2 += smp[k] * smp[k]
        if norm2 > 0.0:
            h = min(h, g[STEP_FRACTION] / math.sqrt(norm2))
    return h


@njit(cache=True)
def _advance_one(kind, prm, tab, g, c, state, i, diameter, density, dt,
                 status, event_t, event_state):
    s = (state[0, i], state[1, i], state[2, i], state[3, i], state[4, i], state[5, i])
    sound = 0.0 < diameter < math.inf and 0.0 < density < math.inf
    for k in range(6):
        sound = sound and math.isfinite(s[k])
    if not sound:  # a state or property the physics cannot take: removed before any step
        _finish(i, INVALID, 0.0, s, status, event_t, event_state)
        return
    coef = particle_coefficients(diameter, density, c)
    r_wall = g[WALL_RADIUS] - g[SURFACE_CONTACT] * 0.5 * diameter
    length = g[LENGTH]
    t = 0.0
    while dt - t > 1e-14 * dt:
        smp0 = _sample(kind, prm, tab, g, s[0], s[1], s[2])
        h = _step_length(g, smp0, dt - t)
        lam = drag_rate(coef, c, smp0[0] - s[3], smp0[1] - s[4], smp0[2] - s[5])
        # A step too large for this particle can send its stages far out of the chamber, where
        # the flow is not defined: halve it until the result is finite and any crossing it
        # makes is located on the boundary.
        halvings = 0
        while True:
            e = _step_from(kind, prm, tab, g, coef, c, lam, h, smp0, s)
            ok = _finite(e)
            which = ALIVE
            best = h
            if ok:
                which = _crossed(e[0], e[1], e[2], r_wall, length)
            if ok and which != ALIVE:
                for b in (WALL, HEADWALL, EXIT):  # the earliest boundary crossed in the step
                    if _boundary(b, e[0], e[1], e[2], r_wall, length) >= 0.0:
                        hb = _locate(kind, prm, tab, g, coef, c, lam, h, smp0, s, b, r_wall,
                                     length)
                        if hb <= best:
                            best, which = hb, b
                e = _step_from(kind, prm, tab, g, coef, c, lam, best, smp0, s)
                scale = r_wall * r_wall if which == WALL else length
                ok = _finite(e) and abs(_boundary(which, e[0], e[1], e[2], r_wall,
                                                  length)) <= 1e-9 * scale
            if ok or halvings == MAX_HALVINGS:
                break
            h *= 0.5
            halvings += 1
        if not ok:
            _finish(i, INVALID, t, s, status, event_t, event_state)
            return
        if which != ALIVE:
            _finish(i, which, t + best, e, status, event_t, event_state)
            return
        s = e
        t += h
    for k in range(6):
        state[k, i] = s[k]


@njit(cache=True)
def _finite(e):
    for k in range(6):
        if not math.isfinite(e[k]):
            return False
    return True


@njit(cache=True)
def _finish(i, which, t, e, status, event_t, event_state):
    """Record particle i's event: status code, time offset t (s), state e."""
    status[i] = which
    event_t[i] = t
    for k in range(6):
        event_state[k, i] = e[k]


@njit(parallel=True, cache=True)
def advance_kernel(kind, prm, tab, g, c, state, diameter, density, n, dt,
                   status, event_t, event_state):
    """Advance particles [0, n) by dt seconds; finished ones get a status and event data
    (time offset from the call's start, s; state at the event)."""
    for i in prange(n):
        status[i] = ALIVE
        _advance_one(kind, prm, tab, g, c, state, i, diameter[i], density[i], dt,
                     status, event_t, event_state)


@njit(parallel=True, cache=True)
def gas_velocity_kernel(kind, prm, tab, g, points, out):
    """Gas velocity (m/s) at points (3, n) in m, into out (3, n)."""
    for i in prange(points.shape[1]):
        out[0, i], out[1, i], out[2, i] = flow_velocity(kind, prm, tab, g, points[0, i],
                                                        points[1, i], points[2, i])


@njit(parallel=True, cache=True)
def acceleration_kernel(kind, prm, tab, g, c, state, diameter, density, out):
    """dv/dt (m/s^2) of every force at particle states (6, n), into out (3, n)."""
    for i in prange(state.shape[1]):
        coef = particle_coefficients(diameter[i], density[i], c)
        out[0, i], out[1, i], out[2, i] = _remainder(
            kind, prm, tab, g, coef, c, 0.0, 1.0, state[0, i], state[1, i], state[2, i],
            state[3, i], state[4, i], state[5, i])

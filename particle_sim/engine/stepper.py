"""The particle integrator: an error-controlled exponential Runge–Kutta method in the
meridional plane, in position and slip (docs/TRACER.md).

Each particle obeys x' = v, v' = lambda(w) w + a(x, w) with the slip w = u(x) - v, lambda =
f / tau_eff (drag, thesis eq. 2.20, 2.23; a: the other forces of chapter 2, `physics.forces`).
Both flows are axisymmetric, so a particle is integrated in (r, theta, z) with its slip in the
local basis (e_r, e_theta, e_z): the gas there depends on (r, z) only, and the swirl costs no
steps. With theta' = v_theta / r, the slip obeys

    w' = G (u - w) - lambda(w) w - a + theta' (w_theta, -w_r, 0),

G the gradient in the local basis (`flows.axisymmetric.meridional_sample`: it carries the frame
terms -u_theta / r, u_r / r), the last term the turning of the basis (together they give the
centrifugal v_theta^2 / r and Coriolis v_r v_theta / r terms of the cylindrical equations).
Within a step theta is carried as the arc psi = r_n (theta - theta_n), r_n the radius at the
step's start, so that psi' = -w_theta + (r_n / r) u_theta + (1 - r_n / r) w_theta has the same
linear part as r' = u_r - w_r and z' = u_z - w_z, and the error norm measures r dtheta.

Near the axis (r < `AXIS_RADIUS_RATIO` a, where theta' = v_theta / r of a particle passing the
axis is unbounded) the particle is integrated in Cartesian coordinates in a frame turning at the
gas's local rotation rate Omega = (curl u)_z / 2 (zero in the SRM): x' = u - Omega x e_z - w,
w' = G (u - w) - lambda w - a + Omega (w_y, -w_x, 0), gravity turned with the frame. Nothing
there divides by r, and a particle that co-rotates with the core costs no steps either.

Over one step the drag slope lambda_n = d(f |w|)/d|w| / tau_eff at the start is frozen into the
linear part L = [[0, -1], [0, -lambda_n]] (per component pair (position, slip)), the rest being
the explicit remainder N. The axial pair also has the gas's axial strain S = du_z/dz at the start
frozen in when the flow stretches (S > 0): L_z = [[S, -1], [0, -lambda_n]], N_z = u_z - S z, so
that a particle rising with the gas (u_z = z Z(r) in both chambers) has its axial growth
integrated exactly; and the shear C = r_n d(u_theta / r)/dr couples r into psi (psi' = C (r -
r_n) - w_theta + N_psi), so that the swirl's change with radius is exact too. The step is the
stiff-order-4 exponential Runge–Kutta method of Hochbruck & Ostermann (2005, SIAM J. Numer.
Anal. 43, eq. 5.19), whose coefficients A(hL) are combinations of phi_k(c hL), c in {1/2, 1};
for a block [[x, -h], [0, y]] of hL (x = 0 or S h, y = -lambda_n h)

    A(hL) = [[A(x), -h (A(x) - A(y)) / (x - y)], [0, A(y)]],

and psi's row has h C A'(0) on r and -h^2 C A[0, 0, y] on w_r (`_weights`),

so a particle of any response time tau_p is stable and accurate at any step, and for
lambda h -> 0 the scheme is a classical fourth-order Runge–Kutta method.

Error control: the embedded solution replaces the fourth stage N4 (the one at t + h) in the
final combination by N5 = N at the step's result (first same as last: that gas sample is the
next step's first), a third-order exponential method; the estimate b_4(hL) (N4 - N5), positions
(r, psi, z or x, y, z) by a and slips by max(U, lambda_n a), over `tolerance`, drives a PI
controller per particle (h_new = h 0.9 err^-0.175 err_prev^0.1, bounded to [0.2, 5] h); a step
with err > 1 is rejected and retried shorter. Each particle keeps its step across calls and
counts its accepted and rejected steps. `max_step` caps the step; `step_fraction` > 0 adds the
bound step_fraction / |grad u| (off by default). Particles are independent (one-way coupling),
so the loop runs in parallel and the result does not depend on the thread count; the advance
kernel releases the GIL while it runs (`simulation.KERNEL_LOCK` keeps launches one at a time).

Boundary crossings (wall r = r_wall = wall_radius_ratio a, less D/2 for surface contact;
headwall z = 0, or D/2 for surface contact; exit z = L) are located inside the step where they
occur: the step length to the crossing is found by regula falsi on the boundary function,
re-integrating from the step's start, so an event's position carries the integrator's accuracy
rather than the step's. At a wall the stepper hands the contact to the wall's model
(`engine.walls.interact`, on the velocity in the tracer's basis: at the side wall the
meridional basis's e_r is the normal): stick and escape end the particle there; a rebound
reflects it at the last located point inside the wall (within 1e-13 of the step of the
crossing) and the step goes on from there, with the reflected slip, until the call's end. A
particle whose rebounds fill the call's record (`bounce_t`, `bounce_data`) pauses there and
goes on in another call of the kernel (`t_start`), from its chamber-frame state as after any
call (the same result to round-off; deterministic, so a re-simulation is exact). A step
whose result is not finite, or whose crossing cannot be put on the boundary (a step far too
large, carrying the stages out of the chamber or across the axis), is rejected and retried at a
quarter; a particle rejected `MAX_REJECTIONS` times in a row, or starting with a non-finite
state or a non-positive size or density, leaves as INVALID.

The gas is read from `profile_table` (the exact profiles, interpolated to ~1e-12).

A call does not cut a particle's last step at its end: the step that carries the particle past
the call's end is remembered (`memo`, `lead`: layout at MEMO_SIZE), the state at the call's end
is that step's dense output (`_dense`: the linear part exactly, N as the quadratic through its
values at the step's start, middle and result), and the next call goes on from where the step
ended. A particle's steps thus do not depend on how its time is split into calls. A crossing
past the call's end is not taken: that step is retaken up to the call's end. The memory is used
only while the particle's chamber-frame state is the one the call left; otherwise (a new
particle, a state written from outside, a change of the physics: lead < 0) the state is
converted to the tracer's form afresh.

All arrays SI: state (6, n) rows x, y, z (m), vx, vy, vz (m/s) in the chamber frame, the state
at the call's end (and at events).
"""

from __future__ import annotations

import math
import os

import numba
import numpy as np
from numba import njit, prange

from ..flows.axisymmetric import (
    G_XX,
    G_XY,
    G_XZ,
    G_YX,
    G_YY,
    G_YZ,
    G_ZX,
    G_ZY,
    G_ZZ,
    LAP_X,
    LAP_Y,
    LAP_Z,
    N_SAMPLE,
    UX,
    UY,
    UZ,
    cartesian_sample,
    cartesian_velocity,
    meridional_sample,
)
from ..flows.bidirectional_vortex import bv_profile
from ..flows.solid_rocket_motor import srm_profile
from ..kernel_cache import tracer_jit
from ..physics.forces import (
    GX,
    GY,
    GZ,
    drag_rate,
    drag_slope,
    other_acceleration,
    particle_coefficients,
)
from ..physics.powers import power_tables, table_power
from .profile_table import S_MAX, table_profile, table_values
from .walls import REBOUND, interact, rebounds_at, side_normal

# numba's workqueue threading layer unless the user chose one: on a machine whose other core is
# busy, an OpenMP parallel region waited ~15 ms for its descheduled worker (measured: 15 ms per
# advance call of a single particle, against 36 us with workqueue; the same throughput at 1e5).
if 'NUMBA_THREADING_LAYER' not in os.environ:
    numba.config.THREADING_LAYER = 'workqueue'

ALIVE, WALL, HEADWALL, EXIT, INVALID = 0, 1, 2, 3, 4
KIND_BV, KIND_SRM = 0, 1
# The tracer's two forms: (r, psi, z, w_r, w_theta, w_z), or Cartesian in a turning frame.
MERIDIONAL, CARTESIAN = 0, 1

_INV_FACTORIAL = 1.0 / np.array([math.factorial(k) for k in range(21)], dtype=np.float64)

# Layout of the geometry/step array `g`.
# INV_RADIUS, GRADIENT_SCALE and LAPLACIAN_SCALE are 1 / a, U / a and U / a^2 (`geometry`).
(RADIUS, VELOCITY, LENGTH, SURFACE_CONTACT, MAX_STEP, STEP_FRACTION, WALL_RADIUS, TOLERANCE,
 AXIS_RADIUS, INV_RADIUS, GRADIENT_SCALE, LAPLACIAN_SCALE) = range(12)
N_GEOMETRY = 12
AXIS_RADIUS_RATIO = 1e-3  # r / a below which a particle is traced in the Cartesian form
AXIS_HYSTERESIS = 2.0  # it returns to the meridional form beyond this times AXIS_RADIUS
MAX_REJECTIONS = 60  # rejected steps in a row before the particle is INVALID
# PI step-size controller (Gustafsson): exponents 0.7/k and 0.4/k for an error of order k = 4.
SAFETY, ALPHA, BETA, MIN_FACTOR, MAX_FACTOR = 0.9, 0.175, 0.1, 0.2, 5.0
# err^-ALPHA and err_prev^BETA from tables (`physics.powers`)
_ERR_SCALE, _ERR_MANTISSA, _ERR_INVERSE, _ERR_SERIES = power_tables(repr(-ALPHA))
_PREV_SCALE, _PREV_MANTISSA, _PREV_INVERSE, _PREV_SERIES = power_tables(repr(BETA))
TWO_PI = 2.0 * math.pi
# The tracer's memory of a particle between calls (`ParticleSet.memo`, one row per particle):
# its last accepted step, for the dense output (frame form, angle phi, r_n, spin, strain, shear;
# frozen drag slope lam; length h; start state; N at the start, at stage 5 (h / 2) and at the
# result), the state the next step starts from (its frame angle, state, gas sample and drag
# rate there) and the chamber-frame state the call left in `state` (the memory holds while
# that is unchanged).
(M_FORM, M_PHI, M_RN, M_SPIN, M_STRAIN, M_SHEAR, M_LAM, M_H) = range(8)
M_START, M_N1, M_N5, M_NEND = 8, 14, 20, 26
M_PHI_NEXT, M_NEXT, M_SAMPLE, M_RATE, M_OUT = 32, 33, 39, 54, 55
MEMO_SIZE = 61


def geometry(radius, velocity, length, surface_contact, wall_radius, max_step, step_fraction,
             tolerance):
    """The geometry/step array `g` (SI): chamber radius a, velocity scale U, length, 1 for
    surface contact (else 0), wall radius, max_step, step_fraction, tolerance."""
    g = np.zeros(N_GEOMETRY)
    g[RADIUS], g[VELOCITY], g[LENGTH] = radius, velocity, length
    g[SURFACE_CONTACT], g[WALL_RADIUS] = surface_contact, wall_radius
    g[MAX_STEP], g[STEP_FRACTION], g[TOLERANCE] = max_step, step_fraction, tolerance
    g[AXIS_RADIUS] = AXIS_RADIUS_RATIO * radius
    g[INV_RADIUS] = 1.0 / radius
    g[GRADIENT_SCALE] = velocity / radius
    g[LAPLACIAN_SCALE] = g[GRADIENT_SCALE] / radius
    return g


@tracer_jit(inline='always')
def _profile(kind, prm, tab, s):
    """The flow profiles at s = r^2: interpolated inside the table, exact beyond it."""
    if s < S_MAX:
        return table_profile(tab, s)
    if kind == KIND_BV:
        return bv_profile(s, prm)
    return srm_profile(s, prm)


@tracer_jit(inline='always')
def _to_si(smp, g):
    """A nondimensional sample (`flows.axisymmetric` slots) in SI: m/s, 1/s, 1/(m s)."""
    u, ga, la = g[VELOCITY], g[GRADIENT_SCALE], g[LAPLACIAN_SCALE]
    return (smp[UX] * u, smp[UY] * u, smp[UZ] * u,
            smp[G_XX] * ga, smp[G_XY] * ga, smp[G_XZ] * ga,
            smp[G_YX] * ga, smp[G_YY] * ga, smp[G_YZ] * ga,
            smp[G_ZX] * ga, smp[G_ZY] * ga, smp[G_ZZ] * ga,
            smp[LAP_X] * la, smp[LAP_Y] * la, smp[LAP_Z] * la)


@tracer_jit(inline='always')
def flow_sample(kind, prm, tab, g, form, p0, p1, p2):
    """Gas velocity (m/s), gradient (1/s, row-major) and Laplacian (1/(m s)) at a position (m)
    of the given form: (r, psi, z) in the local basis, or (x, y, z) in Cartesian components."""
    inv_a = g[INV_RADIUS]
    if form == MERIDIONAL:
        rs, zs = p0 * inv_a, p2 * inv_a
        return _to_si(meridional_sample(rs, zs, _profile(kind, prm, tab, rs * rs)), g)
    xs, ys, zs = p0 * inv_a, p1 * inv_a, p2 * inv_a
    return _to_si(cartesian_sample(xs, ys, zs, _profile(kind, prm, tab, xs * xs + ys * ys)), g)


@tracer_jit
def flow_velocity(kind, prm, tab, g, x, y, z):
    """Gas velocity (m/s) at a point (m)."""
    inv_a = g[INV_RADIUS]
    xs, ys, zs = x * inv_a, y * inv_a, z * inv_a
    s = xs * xs + ys * ys
    prof = table_values(tab, s) if s < S_MAX else _profile(kind, prm, tab, s)
    ux, uy, uz = cartesian_velocity(xs, ys, zs, prof)
    u = g[VELOCITY]
    return ux * u, uy * u, uz * u


@tracer_jit(inline='always')
def _phi(z):
    """(e^z, phi_1(z), ..., phi_5(z)), phi_k(z) = sum_j z^j / (j + k)!."""
    if abs(z) < 1.0:
        return _phi_series(z)
    return _phi_of_exp(z, math.exp(z))


@tracer_jit(inline='always')
def _phi_twice(z):
    """_phi at z / 2 and at z, e^z as (e^(z/2))^2 when |z| >= 1 (one exp fewer a step)."""
    half = _phi(0.5 * z)
    if abs(z) < 1.0:
        return half, _phi_series(z)
    return half, _phi_of_exp(z, half[0] * half[0])


@tracer_jit(inline='always')
def _phi_series(z):
    """_phi for |z| < 1, from the series: to z^15 (its rest < 1e-17 of phi_5), to z^8 for
    |z| < 1/8 (the frozen strain's x = S h, a heavy particle's short step)."""
    p5 = 0.0
    for j in range(15 if abs(z) >= 0.125 else 8, -1, -1):
        p5 = p5 * z + _INV_FACTORIAL[j + 5]
    p4 = 1.0 / 24.0 + z * p5
    p3 = 1.0 / 6.0 + z * p4
    p2 = 0.5 + z * p3
    p1 = 1.0 + z * p2
    return 1.0 + z * p1, p1, p2, p3, p4, p5


@tracer_jit(inline='always')
def _phi_of_exp(z, e):
    """_phi for |z| >= 1 from e = e^z, by the recurrence phi_(k+1) = (phi_k - 1/k!) / z."""
    inv_z = 1.0 / z
    p1 = (e - 1.0) * inv_z
    p2 = (p1 - 1.0) * inv_z
    p3 = (p2 - 0.5) * inv_z
    p4 = (p3 - 1.0 / 6.0) * inv_z
    return e, p1, p2, p3, p4, (p4 - 1.0 / 24.0) * inv_z


@tracer_jit
def _acceleration(smp, coef, c, wx, wy, wz):
    """dv/dt (m/s^2) of every force at the Cartesian gas sample `smp` for the slip w = u - v
    (m/s)."""
    lam = drag_rate(coef, c, wx, wy, wz)
    ax, ay, az = other_acceleration(coef, c, smp, wx, wy, wz, c[GX], c[GY], c[GZ])
    return lam * wx + ax, lam * wy + ay, lam * wz + az


@tracer_jit(inline='always')
def _frame_gravity(c, angle):
    """The gravity vector (m/s^2) in a basis turned by `angle` (rad) about the axis."""
    gx, gy = c[GX], c[GY]
    if gx == 0.0 and gy == 0.0:
        return 0.0, 0.0, c[GZ]
    ca, sa = math.cos(angle), math.sin(angle)
    return gx * ca + gy * sa, gy * ca - gx * sa, c[GZ]


@tracer_jit(inline='always')
def _frame_angle(fr, p, tau):
    """Angle (rad) of the basis of state p, tau (s) into the step of frame fr = (form, phi,
    r_n, Omega): theta = phi + psi / r_n (meridional), phi + Omega tau (Cartesian)."""
    if fr[0] == MERIDIONAL:
        return fr[1] + p[1] / fr[2]
    return fr[1] + fr[3] * tau


@tracer_jit(inline='always')
def _rates(smp, coef, c, p, fr, tau):
    """The parts of N (`_derivative`) that do not depend on the drag: N_x (m/s; its z part
    u_z - strain z and its psi part less shear (r - r_n), the strain fr[4] and the shear fr[5]
    frozen in the linear part) and K = G (u - w) - a(w) + spin J w (m/s^2), N_w = (lam -
    lambda(w)) w + K."""
    wx, wy, wz = p[3], p[4], p[5]
    ux, uy, uz = smp[UX], smp[UY], smp[UZ]
    vx, vy, vz = ux - wx, uy - wy, uz - wz
    if fr[0] == MERIDIONAL:
        inv_r = 1.0 / p[0] if p[0] > 0.0 else math.nan  # a stage across the axis: retried
        spin = vy * inv_r
        rho = fr[2] * inv_r
        nx, ny = ux, rho * uy + (1.0 - rho) * wy - fr[5] * (p[0] - fr[2])
    else:
        spin = fr[3]
        nx, ny = ux + spin * p[1], uy - spin * p[0]
    gx, gy, gz = _frame_gravity(c, _frame_angle(fr, p, tau))
    ax, ay, az = other_acceleration(coef, c, smp, wx, wy, wz, gx, gy, gz)
    return (nx, ny, uz - fr[4] * p[2],
            smp[G_XX] * vx + smp[G_XY] * vy + smp[G_XZ] * vz - ax + spin * wy,
            smp[G_YX] * vx + smp[G_YY] * vy + smp[G_YZ] * vz - ay - spin * wx,
            smp[G_ZX] * vx + smp[G_ZY] * vy + smp[G_ZZ] * vz - az)


@tracer_jit(inline='always')
def _with_drag(k, lam, rate, p):
    """N from `_rates`' k at the state p with the frozen slope lam and the drag rate `rate`
    (1/s) there."""
    dl = lam - rate
    return k[0], k[1], k[2], dl * p[3] + k[3], dl * p[4] + k[4], dl * p[5] + k[5]


@tracer_jit(inline='always')
def _derivative(smp, coef, c, lam, rate, p, fr, tau):
    """N = (N_x, N_w) of the module docstring at the state p = (position, slip (m/s)) of frame
    fr, tau (s) into the step, with the gas sample `smp` there and the drag rate lambda(w) =
    `rate` (1/s): N_x (m/s) and N_w = (lam - lambda(w)) w + G (u - w) - a(w) + spin J w
    (m/s^2), spin = theta' (meridional) or Omega (Cartesian)."""
    return _with_drag(_rates(smp, coef, c, p, fr, tau), lam, rate, p)


@tracer_jit(inline='always')
def _stage(kind, prm, tab, g, coef, c, lam, fr, tau, p):
    """_derivative at the stage p, tau (s) into the step: the gas sampled at p's position."""
    return _derivative(flow_sample(kind, prm, tab, g, fr[0], p[0], p[1], p[2]), coef, c, lam,
                       drag_rate(coef, c, p[3], p[4], p[5]), p, fr, tau)


@tracer_jit(inline='always')
def _start(s, k):
    """exp(c hL) applied to s = (x, w) at a step's start (r = r_n), k = (cx, cw, ez, cxz,
    gw): (x + cx w, cw w) for r and psi (or x and y), psi also gw w_r, (ez z + cxz w_z, cw w_z)
    for z."""
    cx, cw, ez, cxz, gw = k
    return (s[0] + cx * s[3], s[1] + cx * s[4] + gw * s[3], ez * s[2] + cxz * s[5], cw * s[3],
            cw * s[4], cw * s[5])


@tracer_jit(inline='always')
def _plus(p, k, f):
    """p = (x, w) plus N = f with the weights k = (a_x, beta, a_w, a_z, beta_z, g_r, g_w):
    a_x N_x + beta N_w in the position (a_z, beta_z for z; psi also g_r N_r + g_w N_w_r), a_w
    N_w in the slip."""
    return (p[0] + k[0] * f[0] + k[1] * f[3],
            p[1] + k[0] * f[1] + k[1] * f[4] + k[5] * f[0] + k[6] * f[3],
            p[2] + k[3] * f[2] + k[4] * f[5], p[3] + k[2] * f[3], p[4] + k[2] * f[4],
            p[5] + k[2] * f[5])


@tracer_jit(inline='always')
def _coefficients(q0, q1, q2, q3, p0, p1, p2, p3):
    """The method's coefficient functions at one eigenvalue x of hL, from q_k = phi_k(x / 2) and
    p_k = phi_k(x): exp(hL / 2), exp(hL), then a_21, a_31, a_32, a_41, a_42, a_51, a_52, a_54,
    b_1, b_4, b_5 over h (Hochbruck & Ostermann 2005, eq. 5.19; a_43 = a_42, a_53 = a_52)."""
    a52 = 0.5 * q2 - p3 + 0.25 * p2 - 0.5 * q3
    a54 = 0.25 * q2 - a52
    return (q0, p0, 0.5 * q1, 0.5 * q1 - q2, q2, p1 - 2.0 * p2, p2, 0.5 * q1 - 2.0 * a52 - a54,
            a52, a54, p1 - 3.0 * p2 + 4.0 * p3, 4.0 * p3 - p2, 4.0 * p2 - 8.0 * p3)


# phi_0..phi_3 at 0; _coefficients there (the r and psi rows: a classical Runge–Kutta method)
# and their derivatives there (phi_k'(0) = 1/(k + 1)!, of phi_k(x / 2) half that)
_AT_ZERO_PHI = (1.0, 1.0, 0.5, 1.0 / 6.0)
_AT_ZERO = (1.0, 1.0, 0.5, 0.0, 0.5, 0.0, 0.5, 0.25, 0.125, 0.0, 1.0 / 6.0, 1.0 / 6.0,
            2.0 / 3.0)
_SLOPE_AT_ZERO = _coefficients.py_func(0.5, 0.25, 1.0 / 12.0, 1.0 / 48.0, 1.0, 0.5, 1.0 / 6.0,
                                       1.0 / 24.0)


@tracer_jit(inline='always')
def _phi_divided(x, y, px, py):
    """(phi_k(x) - phi_k(y)) / (x - y) for k = 0..3, x >= 0 >= y, x > y, from px = _phi(x) and
    py = _phi(y): the series of the divided differences when both are within (-1, 1), else
    directly (then x - y >= 1, and the difference loses at most a digit)."""
    if x - y < 1.0:
        d3, hm, ym = 0.0, 1.0, 1.0  # d3 = sum_m H_m / (m + 4)!, H_m = sum_i x^i y^(m - i)
        for m in range(17 if x - y >= 0.125 else 11):
            d3 += hm * _INV_FACTORIAL[m + 4]
            ym *= y
            hm = x * hm + ym
        d2 = x * d3 + py[3]  # (phi_k(x) - phi_k(y)) / (x - y) = x D_(k+1) + phi_(k+1)(y)
        d1 = x * d2 + py[2]
        return x * d1 + py[1], d1, d2, d3
    inv = 1.0 / (x - y)
    return ((px[0] - py[0]) * inv, (px[1] - py[1]) * inv, (px[2] - py[2]) * inv,
            (px[3] - py[3]) * inv)


@tracer_jit(inline='always')
def _weights(j, cp, sl, po, cz, gw, h, shear):
    """The weights (h a_x, h beta, h a_w, h a_z, h beta_z, h g_r, h g_w) of N_x and N_w in a
    stage's position and slip (`_plus`) for coefficient j of `_coefficients`. Each coefficient
    A(hL) is, per block [[x, -h], [0, y]] of hL, [[A(x), -h (A(x) - A(y)) / (x - y)], [0,
    A(y)]]: A at the slip's eigenvalue y = -lam h (sl), at the position's (0 for r and psi:
    _AT_ZERO; the frozen strain times h for z: po), and its divided differences (cp for r and
    psi, cz for z). The shear C couples r into psi (psi' = C (r - r_n) - w_theta + N_psi): in
    psi's row A(hL) has h C A'(0) on r and -h^2 C A[0, 0, y] on w_r, the paths psi <- r and
    psi <- r <- w_r of the triangular (psi, r, w_theta, w_r) matrix, with its confluent divided
    difference gw = A[0, 0, y] (of phi_k(c x): c^2 phi_(k+2)(c y))."""
    return (h * _AT_ZERO[j], -h * h * cp[j], h * sl[j], h * po[j], -h * h * cz[j],
            h * h * shear * _SLOPE_AT_ZERO[j], -h * h * h * shear * gw[j])


@tracer_jit(inline='always')
def _exp_weights(j, cp, sl, po, cz, gw, h, shear):
    """The weights (cx, cw, ez, cxz, gw) of exp(c hL) (`_start`), c = 1/2 for j = 0, 1 for
    j = 1."""
    return -h * cp[j], sl[j], po[j], -h * cz[j], -h * h * shear * gw[j]


@tracer_jit
def etd_step(kind, prm, tab, g, coef, c, lam, fr, h, f1, s0):
    """One step of length h (s) of the stiff-order-4 exponential Runge–Kutta method of
    Hochbruck & Ostermann (2005, SIAM J. Numer. Anal. 43, eq. 5.19) from the state s0 =
    (position, slip) of frame fr, where N is f1 (`_derivative` with the drag rate lam, the
    axial strain fr[4] and the shear fr[5], 1/s, frozen for the step).

    Each coefficient a_ij(hL), b_j(hL) is a combination of phi_k(c hL), c in {1/2, 1}, for the
    blocks L = [[0, -1], [0, -lam]] (r, psi) and [[strain, -1], [0, -lam]] (z), psi coupled to
    r by the shear: the weights below are those of N_x and N_w in the position and slip of
    each stage (`_weights`).
    Returns the new state; for the error estimate, the fourth stage's N (the stage at t + h);
    for the dense output, the fifth's (at t + h / 2); and the fourth's weights in the result.
    """
    y = -lam * h
    (e2, q1, q2, q3, q4, q5), (e1, p1, p2, p3, p4, p5) = _phi_twice(y)  # phi_k(c y), c = 1/2, 1
    sl = _coefficients(e2, q1, q2, q3, e1, p1, p2, p3)
    # (A(0) - A(y)) / -y: phi_k(c y) - 1/k! = c y phi_(k+1)(c y); A[0, 0, y]: c^2 phi_(k+2)
    cp = _coefficients(0.5 * q1, 0.5 * q2, 0.5 * q3, 0.5 * q4, p1, p2, p3, p4)
    gw = _coefficients(0.25 * q2, 0.25 * q3, 0.25 * q4, 0.25 * q5, p2, p3, p4, p5)
    po, cz = _AT_ZERO, cp
    if fr[4] > 0.0:
        x = fr[4] * h
        xh, xf = _phi_twice(x)
        dh = _phi_divided(0.5 * x, 0.5 * y, xh, (e2, q1, q2, q3, q4))
        df = _phi_divided(x, y, xf, (e1, p1, p2, p3, p4))
        po = _coefficients(xh[0], xh[1], xh[2], xh[3], xf[0], xf[1], xf[2], xf[3])
        cz = _coefficients(0.5 * dh[0], 0.5 * dh[1], 0.5 * dh[2], 0.5 * dh[3], df[0], df[1],
                           df[2], df[3])
    sh = fr[5]
    k21 = _weights(2, cp, sl, po, cz, gw, h, sh)
    k31 = _weights(3, cp, sl, po, cz, gw, h, sh)
    k32 = _weights(4, cp, sl, po, cz, gw, h, sh)
    k41 = _weights(5, cp, sl, po, cz, gw, h, sh)
    k42 = _weights(6, cp, sl, po, cz, gw, h, sh)
    k51 = _weights(7, cp, sl, po, cz, gw, h, sh)
    k52 = _weights(8, cp, sl, po, cz, gw, h, sh)
    k54 = _weights(9, cp, sl, po, cz, gw, h, sh)
    kb1 = _weights(10, cp, sl, po, cz, gw, h, sh)
    kb4 = _weights(11, cp, sl, po, cz, gw, h, sh)
    kb5 = _weights(12, cp, sl, po, cz, gw, h, sh)
    hh = 0.5 * h
    half = _start(s0, _exp_weights(0, cp, sl, po, cz, gw, h, sh))
    full = _start(s0, _exp_weights(1, cp, sl, po, cz, gw, h, sh))
    f2 = _stage(kind, prm, tab, g, coef, c, lam, fr, hh, _plus(half, k21, f1))
    f3 = _stage(kind, prm, tab, g, coef, c, lam, fr, hh, _plus(_plus(half, k31, f1), k32, f2))
    s23 = (f2[0] + f3[0], f2[1] + f3[1], f2[2] + f3[2], f2[3] + f3[3], f2[4] + f3[4],
           f2[5] + f3[5])
    f4 = _stage(kind, prm, tab, g, coef, c, lam, fr, h, _plus(_plus(full, k41, f1), k42, s23))
    f5 = _stage(kind, prm, tab, g, coef, c, lam, fr, hh,
                _plus(_plus(_plus(half, k51, f1), k52, s23), k54, f4))
    return _plus(_plus(_plus(full, kb1, f1), kb4, f4), kb5, f5), f4, f5, kb4


@tracer_jit
def _step_from(kind, prm, tab, g, coef, c, lam, fr, h, f1, s):
    """The state after etd_step of length h from s."""
    return etd_step(kind, prm, tab, g, coef, c, lam, fr, h, f1, s)[0]


@tracer_jit(inline='always')
def _radius2(form, p):
    """r^2 (m^2) of the position of state p."""
    if form == MERIDIONAL:
        return p[0] * p[0]
    return p[0] * p[0] + p[1] * p[1]


@tracer_jit
def _boundary(which, form, p, r_wall, z_head, length):
    """Signed distance-like boundary function, < 0 inside: wall (r^2 - r_w^2), headwall
    (z_head - z), exit (z - L)."""
    if which == WALL:
        return _radius2(form, p) - r_wall * r_wall
    if which == HEADWALL:
        return z_head - p[2]
    return p[2] - length


@tracer_jit
def _crossed(form, p, r_wall, z_head, length):
    """The first boundary (WALL, HEADWALL, EXIT) the state's position is beyond, or ALIVE."""
    if _radius2(form, p) >= r_wall * r_wall:
        return WALL
    if p[2] <= z_head:
        return HEADWALL
    if p[2] >= length:
        return EXIT
    return ALIVE


@tracer_jit
def _locate(kind, prm, tab, g, coef, c, lam, fr, h, f1, s0, which, r_wall, z_head, length):
    """Step lengths (lo, hi) in [0, h] bracketing the crossing of boundary `which` (regula
    falsi, Illinois): the state at hi is on or beyond it, at lo inside."""
    form = fr[0]
    lo, hi = 0.0, h
    f_lo = _boundary(which, form, s0, r_wall, z_head, length)
    e = _step_from(kind, prm, tab, g, coef, c, lam, fr, h, f1, s0)
    f_hi = _boundary(which, form, e, r_wall, z_head, length)
    side = 0
    for _ in range(60):
        if f_hi == f_lo:
            break
        mid = (lo * f_hi - hi * f_lo) / (f_hi - f_lo)
        if not (lo < mid < hi):
            mid = 0.5 * (lo + hi)
        e = _step_from(kind, prm, tab, g, coef, c, lam, fr, mid, f1, s0)
        f_mid = _boundary(which, form, e, r_wall, z_head, length)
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
    return lo, hi


@tracer_jit
def _gradient_norm(smp):
    """|grad u| (1/s), the Frobenius norm (the same in any orthonormal basis)."""
    norm2 = 0.0
    for k in range(G_XX, G_ZZ + 1):
        norm2 += smp[k] * smp[k]
    return math.sqrt(norm2)


@tracer_jit
def _step_bound(g, smp):
    """The largest step (s) allowed before error control: max_step, and step_fraction /
    |grad u| at the sample when step_fraction > 0."""
    h = g[MAX_STEP]
    if g[STEP_FRACTION] > 0.0:
        norm = _gradient_norm(smp)
        if norm > 0.0:
            h = min(h, g[STEP_FRACTION] / norm)
    return h


@tracer_jit
def _initial_step(g, smp):
    """A first step (s) for a new particle: tolerance^(1/4) / (2 |grad u|) at its position, or
    a / U if the flow is slower there (the controller corrects it within a step or two)."""
    flow_rate = max(_gradient_norm(smp), g[VELOCITY] / g[RADIUS])
    if not flow_rate > 0.0:  # still gas
        return g[MAX_STEP]
    return 0.5 * math.sqrt(math.sqrt(g[TOLERANCE])) / flow_rate


@tracer_jit
def _error_norm(g, lam, f4, f5, kb4, sheared):
    """The step's error estimate over the tolerance (docs/TRACER.md): b_4(hL) (N4 - N5), the
    difference of the method and its embedded third-order twin; position (r, psi = r_n dtheta,
    z or x, y, z) by a, slip by max(U, lam a) (a slip error fades within 1 / lam). psi's part
    also carries r's, turned into psi over the step by the frozen shear: `sheared` = |C| h / 2."""
    dx = dw = 0.0
    err_r = 0.0
    for k in range(3):
        dnx, dnw = f4[k] - f5[k], f4[k + 3] - f5[k + 3]
        bx, bw = (kb4[3], kb4[4]) if k == 2 else (kb4[0], kb4[1])
        e = abs(bx * dnx + bw * dnw + (kb4[5] * (f4[0] - f5[0]) + kb4[6] * (f4[3] - f5[3])
                                       if k == 1 else 0.0))
        if k == 0:
            err_r = e
        elif k == 1:
            e += sheared * err_r
        dx = max(dx, e)
        dw = max(dw, abs(kb4[2] * dnw))
    return max(dx / g[RADIUS], dw / _speed_scale(g, lam)) / g[TOLERANCE]


@tracer_jit
def _speed_scale(g, lam):
    """The error control's velocity scale (m/s): max(U, lam a), 1 in still gas and no drag."""
    speed = max(g[VELOCITY], lam * g[RADIUS])
    return speed if speed > 0.0 else 1.0


@tracer_jit
def _controller_factor(err, err_prev):
    """PI step-size factor from this step's and the last accepted step's error norms."""
    if err <= 0.0:
        return MAX_FACTOR
    f = (SAFETY * table_power(err, -ALPHA, _ERR_SCALE, _ERR_MANTISSA, _ERR_INVERSE, _ERR_SERIES)
         * table_power(err_prev, BETA, _PREV_SCALE, _PREV_MANTISSA, _PREV_INVERSE,
                       _PREV_SERIES))
    return min(MAX_FACTOR, max(MIN_FACTOR, f))


@tracer_jit
def _wrap(angle):
    """The angle (rad) in [-pi, pi)."""
    return angle - TWO_PI * math.floor(angle / TWO_PI + 0.5)


@tracer_jit
def _meridional(kind, prm, tab, g, phi, x, y, z, vx, vy, vz):
    """The meridional form of a Cartesian state (position (x, y, z) in a basis turned by phi,
    velocity v in that basis): (theta, (r, 0, z, w_r, w_theta, w_z), the gas sample there)."""
    r = math.hypot(x, y)
    alpha = math.atan2(y, x)
    ca, sa = math.cos(alpha), math.sin(alpha)
    smp = flow_sample(kind, prm, tab, g, MERIDIONAL, r, 0.0, z)
    s = (r, 0.0, z, smp[UX] - (ca * vx + sa * vy), smp[UY] - (ca * vy - sa * vx),
         smp[UZ] - vz)
    return _wrap(phi + alpha), s, smp


@tracer_jit
def _from_cartesian(kind, prm, tab, g, sv):
    """The tracer's state of a particle at the chamber-frame state sv = (x, v), SI: (form,
    frame angle phi (rad), state (position, slip), the gas sample there)."""
    x, y, z, vx, vy, vz = sv
    r = math.hypot(x, y)
    if r > 0.0 and r >= g[AXIS_RADIUS]:
        phi, s, smp = _meridional(kind, prm, tab, g, 0.0, x, y, z, vx, vy, vz)
        return MERIDIONAL, phi, s, smp
    smp = flow_sample(kind, prm, tab, g, CARTESIAN, x, y, z)
    return CARTESIAN, 0.0, (x, y, z, smp[UX] - vx, smp[UY] - vy, smp[UZ] - vz), smp


@tracer_jit
def _to_cartesian(fr, p, smp, tau):
    """The chamber-frame state (x, v), SI, of state p (gas sample `smp`, or just the gas
    velocity there) tau (s) into the step of frame fr."""
    alpha = _frame_angle(fr, p, tau)
    px, py = (p[0], 0.0) if fr[0] == MERIDIONAL else (p[0], p[1])
    vx, vy, vz = smp[UX] - p[3], smp[UY] - p[4], smp[UZ] - p[5]
    ca, sa = math.cos(alpha), math.sin(alpha)
    return (ca * px - sa * py, sa * px + ca * py, p[2], ca * vx - sa * vy, sa * vx + ca * vy,
            vz)


@tracer_jit(inline='always')
def _quadratic(memo, i, k):
    """Component k of particle i's remembered step: start (position, slip) and the quadratic
    A + B s + C s^2 of N through its values at s = 0, h / 2 and h: (x0, w0, A_x, B_x, C_x,
    A_w, B_w, C_w)."""
    h = memo[i, M_H]
    a_x, a_w = memo[i, M_N1 + k], memo[i, M_N1 + 3 + k]
    m_x, m_w = memo[i, M_N5 + k], memo[i, M_N5 + 3 + k]
    e_x, e_w = memo[i, M_NEND + k], memo[i, M_NEND + 3 + k]
    inv_h = 1.0 / h
    return (memo[i, M_START + k], memo[i, M_START + 3 + k], a_x,
            (4.0 * m_x - 3.0 * a_x - e_x) * inv_h, 2.0 * (a_x - 2.0 * m_x + e_x) * inv_h * inv_h,
            a_w, (4.0 * m_w - 3.0 * a_w - e_w) * inv_h,
            2.0 * (a_w - 2.0 * m_w + e_w) * inv_h * inv_h)


@tracer_jit(inline='always')
def _dense_pair(q, tau, po, cp, sl):
    """One component of _dense: (position, slip), from its _quadratic q, the block's phi_k
    (k = 0..3) at its position's eigenvalue (po), their divided differences (cp) and phi_k at
    -lam tau (sl)."""
    x0, w0, a_x, b_x, c_x, a_w, b_w, c_w = q
    w = sl[0] * w0 + tau * (sl[1] * a_w + tau * (sl[2] * b_w + 2.0 * tau * sl[3] * c_w))
    x = (po[0] * x0 - tau * cp[0] * w0 + tau * (po[1] * a_x - tau * cp[1] * a_w)
         + tau * tau * (po[2] * b_x - tau * cp[2] * b_w)
         + 2.0 * tau * tau * tau * (po[3] * c_x - tau * cp[3] * c_w))
    return x, w


@tracer_jit
def _dense(memo, i, tau):
    """The state (position, slip) tau (s) into particle i's remembered step, in that step's
    frame (docs/TRACER.md, "Dense output"): N as the quadratic A + B s + C s^2 through its
    values at the step's start, at stage 5 (h / 2) and at the result, integrated with the
    linear part exactly, u(tau) = exp(tau L) u_n + tau phi_1(tau L) A + tau^2 phi_2(tau L) B
    + 2 tau^3 phi_3(tau L) C; psi's row with the shear's coupling to r (r = r_n at the
    start): C (tau^2 (A_r / 2 - tau phi_3 A_wr) + tau^3 (B_r / 6 - tau phi_4 B_wr)
    + 2 tau^4 (C_r / 24 - tau phi_5 C_wr) - tau^2 phi_2 w_r0)."""
    y = -memo[i, M_LAM] * tau
    sl = _phi(y)
    cp = (sl[1], sl[2], sl[3], sl[4])  # (phi_k(0) - phi_k(y)) / -y = phi_(k+1)(y)
    qr = _quadratic(memo, i, 0)
    x0, w0 = _dense_pair(qr, tau, _AT_ZERO_PHI, cp, sl)
    x1, w1 = _dense_pair(_quadratic(memo, i, 1), tau, _AT_ZERO_PHI, cp, sl)
    _, wr0, a_r, b_r, c_r, a_wr, b_wr, c_wr = qr
    x1 += memo[i, M_SHEAR] * tau * tau * (
        a_r / 2.0 - tau * sl[3] * a_wr - sl[2] * wr0
        + tau * (b_r / 6.0 - tau * sl[4] * b_wr + tau * (c_r / 12.0 - 2.0 * tau * sl[5] * c_wr)))
    po, cz = _AT_ZERO_PHI, cp
    if memo[i, M_STRAIN] > 0.0:
        x = memo[i, M_STRAIN] * tau
        px = _phi(x)
        po, cz = (px[0], px[1], px[2], px[3]), _phi_divided(x, y, px, sl)
    x2, w2 = _dense_pair(_quadratic(memo, i, 2), tau, po, cz, sl)
    return x0, x1, x2, w0, w1, w2


@tracer_jit
def _dense_output(kind, prm, tab, g, memo, i, tau):
    """The chamber-frame state (x, v), SI, tau (s) into particle i's remembered step."""
    fr = (int(memo[i, M_FORM]), memo[i, M_PHI], memo[i, M_RN], memo[i, M_SPIN],
          memo[i, M_STRAIN], memo[i, M_SHEAR])
    p = _dense(memo, i, tau)  # at (r, 0, z) the Cartesian gas velocity is the local one
    gas = flow_velocity(kind, prm, tab, g, p[0], p[1] if fr[0] == CARTESIAN else 0.0, p[2])
    return _to_cartesian(fr, p, gas, tau)


@tracer_jit
def _remember_step(memo, i, fr, lam, h, s, f1, f5, f_end):
    """Keep particle i's accepted step for _dense (the layout of MEMO_SIZE)."""
    (memo[i, M_FORM], memo[i, M_PHI], memo[i, M_RN], memo[i, M_SPIN], memo[i, M_STRAIN],
     memo[i, M_SHEAR]) = fr
    memo[i, M_LAM], memo[i, M_H] = lam, h
    for k in range(6):
        memo[i, M_START + k] = s[k]
        memo[i, M_N1 + k] = f1[k]
        memo[i, M_N5 + k] = f5[k]
        memo[i, M_NEND + k] = f_end[k]


@tracer_jit
def _remember_next(memo, state, i, form, phi, s, smp, rate, out):
    """Keep what particle i's next step starts from (form, frame angle, state, gas sample, drag
    rate), and write the chamber-frame state `out` to state and memory."""
    memo[i, M_FORM], memo[i, M_PHI_NEXT], memo[i, M_RATE] = form, phi, rate
    for k in range(6):
        memo[i, M_NEXT + k] = s[k]
        memo[i, M_OUT + k] = out[k]
        state[k, i] = out[k]
    for k in range(N_SAMPLE):
        memo[i, M_SAMPLE + k] = smp[k]


@tracer_jit
def _recalled(memo, state, i):
    """Whether particle i's memory holds: its chamber-frame state is the one the last call
    left (anything else, a new particle or a state written from outside, starts afresh)."""
    for k in range(6):
        if state[k, i] != memo[i, M_OUT + k]:
            return False
    return True


# Inlined into the advance kernel, its one caller: the call passed 28 arrays a particle and a
# tick. Inlined, the engine's tick is ~7 % faster (the same steps; BENCHMARKS.md, Live at the
# default slow motion) and the first compile ~16 s longer.
@tracer_jit(forceinline=True)
def _advance_one(kind, prm, tab, g, c, walls, state, memo, lead, i, diameter, density, dt, t0,
                 step, error, steps, rejected, rebounds, status, event_t, event_state, outcome,
                 guard, t_reached, bounce_count, bounce_t, bounce_data):
    sv = (state[0, i], state[1, i], state[2, i], state[3, i], state[4, i], state[5, i])
    sound = 0.0 < diameter < math.inf and 0.0 < density < math.inf
    for k in range(6):
        sound = sound and math.isfinite(sv[k])
    if not sound:  # a state or property the physics cannot take: removed before any step
        _finish(i, INVALID, t0, sv, status, event_t, event_state)
        return
    t = t0
    recalled = t0 == 0.0 and lead[i] >= 0.0 and _recalled(memo, state, i)
    if recalled:
        t = lead[i]  # the particle is already there: its remembered step ends at lead
        if dt - t <= 1e-14 * dt:  # and this call ends inside that step: its dense output
            out = _dense_output(kind, prm, tab, g, memo, i, dt - (t - memo[i, M_H]))
            lead[i] = max(t - dt, 0.0)
            for k in range(6):
                memo[i, M_OUT + k] = out[k]
                state[k, i] = out[k]
            return
        form, phi = int(memo[i, M_FORM]), memo[i, M_PHI_NEXT]
        s = (memo[i, M_NEXT], memo[i, M_NEXT + 1], memo[i, M_NEXT + 2], memo[i, M_NEXT + 3],
             memo[i, M_NEXT + 4], memo[i, M_NEXT + 5])
        smp0 = (memo[i, M_SAMPLE], memo[i, M_SAMPLE + 1], memo[i, M_SAMPLE + 2],
                memo[i, M_SAMPLE + 3], memo[i, M_SAMPLE + 4], memo[i, M_SAMPLE + 5],
                memo[i, M_SAMPLE + 6], memo[i, M_SAMPLE + 7], memo[i, M_SAMPLE + 8],
                memo[i, M_SAMPLE + 9], memo[i, M_SAMPLE + 10], memo[i, M_SAMPLE + 11],
                memo[i, M_SAMPLE + 12], memo[i, M_SAMPLE + 13], memo[i, M_SAMPLE + 14])
        rate0 = memo[i, M_RATE]
    else:
        form, phi, s, smp0 = _from_cartesian(kind, prm, tab, g, sv)
    coef = particle_coefficients(diameter, density, c)  # not needed by a dense output alone
    if not recalled:
        rate0 = drag_rate(coef, c, s[3], s[4], s[5])
    r_wall = g[WALL_RADIUS] - g[SURFACE_CONTACT] * 0.5 * diameter
    z_head = g[SURFACE_CONTACT] * 0.5 * diameter
    length = g[LENGTH]
    r_axis = g[AXIS_RADIUS]
    lead[i] = -1.0
    h = step[i] if step[i] > 0.0 else _initial_step(g, smp0)
    err_prev = error[i] if error[i] > 0.0 else 1.0
    # The next step's K (`_rates`) carried from the last step's result, where it was found for
    # the error estimate: the same in the meridional form at theta' and r_n of the new step (but
    # for N_psi, rho = 1 there: u_theta), unless gravity turns with the basis.
    carry = c[GX] == 0.0 and c[GY] == 0.0
    carried = False
    k0 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    while dt - t > 1e-14 * dt:
        r2 = _radius2(form, s)
        if form == MERIDIONAL and r2 < r_axis * r_axis:  # (r, 0, z) is Cartesian at phi
            form = CARTESIAN
            carried = False
        elif form == CARTESIAN and r2 > 0.0 and r2 >= (AXIS_HYSTERESIS * r_axis) ** 2:
            vel = (smp0[UX] - s[3], smp0[UY] - s[4], smp0[UZ] - s[5])
            phi, s, smp0 = _meridional(kind, prm, tab, g, phi, s[0], s[1], s[2], vel[0],
                                       vel[1], vel[2])
            form = MERIDIONAL
        spin = 0.5 * (smp0[G_YX] - smp0[G_XY]) if form == CARTESIAN else 0.0
        strain = max(smp0[G_ZZ], 0.0)  # frozen into the (z, w_z) block when the flow stretches
        # r_n d(u_theta / r)/dr, frozen into psi's coupling to r (the local G_theta_r + G_r_theta)
        shear = smp0[G_YX] + smp0[G_XY] if form == MERIDIONAL else 0.0
        fr = (form, phi, s[0], spin, strain, shear)
        h = min(h, _step_bound(g, smp0))
        lam = drag_slope(coef, rate0)
        f1 = _with_drag((k0[0], k0[1], k0[2] - strain * s[2], k0[3], k0[4], k0[5]), lam, rate0,
                        s) if carried else _derivative(smp0, coef, c, lam, rate0, s, fr, 0.0)
        misses = 0
        cut = False  # the step ends at the call's end (a crossing found past it)
        smp1, rate1, f_end, k_end = smp0, rate0, f1, f1
        while True:  # until a step is accepted: finite, within the tolerance, any crossing located
            h_try = min(h, dt - t) if cut else h
            e, f4, f5, kb4 = etd_step(kind, prm, tab, g, coef, c, lam, fr, h_try, f1, s)
            err = math.inf
            if _finite(e):
                smp1 = flow_sample(kind, prm, tab, g, form, e[0], e[1], e[2])
                rate1 = drag_rate(coef, c, e[3], e[4], e[5])
                k_end = _rates(smp1, coef, c, e, fr, h_try)
                f_end = _with_drag(k_end, lam, rate1, e)
                err = _error_norm(g, lam, f4, f_end, kb4, 0.5 * abs(shear) * h_try)
            which, best = ALIVE, h_try
            if err <= 1.0:
                which = _crossed(form, e, r_wall, z_head, length)
                if which == ALIVE:
                    break
                best, which, e, smp1 = _first_crossing(kind, prm, tab, g, coef, c, lam, fr,
                                                       h_try, f1, s, e, r_wall, z_head, length,
                                                       walls)
                if which != INVALID and t + best > dt and not cut:
                    cut = True  # past the call's end: the step is retaken up to it
                    continue
                if which != INVALID:
                    break
            misses += 1
            rejected[i] += 1
            if misses == MAX_REJECTIONS:
                _finish(i, INVALID, t, _to_cartesian(fr, s, smp0, 0.0), status, event_t,
                        event_state)
                step[i] = h
                return
            # a result not finite, or a crossing off the boundary, comes from stages far
            # outside the flow (or across the axis) and says nothing of the error: a quarter
            h = h_try * (0.25 if err == math.inf or which == INVALID else
                         max(MIN_FACTOR, SAFETY * math.exp(-0.25 * math.log(err))))
        steps[i] += 1
        if which == WALL or which == HEADWALL:
            # the wall model (engine.walls) on the velocity in the tracer's basis: at the side
            # wall the meridional basis's e_r is the wall's normal
            nx, ny, nz = ((1.0, 0.0, 0.0) if form == MERIDIONAL else side_normal(e[0], e[1])) \
                if which == WALL else (0.0, 0.0, -1.0)
            model, reason, ux, uy, uz = interact(
                walls, which == HEADWALL, rebounds[i],
                g[TOLERANCE] * _speed_scale(g, drag_slope(coef, rate1)),
                smp1[UX] - e[3], smp1[UY] - e[4], smp1[UZ] - e[5], nx, ny, nz)
            if model == REBOUND:  # reflected on the boundary: the step goes on from there
                reflected = (e[0], e[1], e[2], smp1[UX] - ux, smp1[UY] - uy, smp1[UZ] - uz)
                t += best
                _record_bounce(i, which, t, _to_cartesian(fr, e, smp1, best),
                               _to_cartesian(fr, reflected, smp1, best), rebounds, steps,
                               rejected, bounce_count, bounce_t, bounce_data)
                phi = _wrap(_frame_angle(fr, e, best))
                s = (e[0], 0.0, e[2], reflected[3], reflected[4], reflected[5]) \
                    if form == MERIDIONAL else reflected
                smp0, rate0 = smp1, drag_rate(coef, c, s[3], s[4], s[5])
                carried = False
                if bounce_count[i] == bounce_t.shape[1]:  # the call's record is full: pause
                    t_reached[i] = t
                    break
                continue
            outcome[i], guard[i] = model, reason
        if which != ALIVE:
            step[i] = h
            _finish(i, which, t + best, _to_cartesian(fr, e, smp1, best), status, event_t,
                    event_state)
            return
        if h_try == h:  # a step retaken up to the call's end keeps the controller's proposal
            h = h_try * (_controller_factor(err, err_prev) if misses == 0 else
                         min(1.0, _controller_factor(err, err_prev)))
            err_prev = max(err, 1e-4)
        phi_next = _wrap(_frame_angle(fr, e, h_try))
        s_next = (e[0], 0.0, e[2], e[3], e[4], e[5]) if form == MERIDIONAL else e
        if t + h_try > dt:  # past the call's end: the state there is the step's dense output
            _remember_step(memo, i, fr, lam, h_try, s, f1, f5, f_end)
            _remember_next(memo, state, i, form, phi_next, s_next, smp1, rate1,
                           _dense_output(kind, prm, tab, g, memo, i, dt - t))
            lead[i] = t + h_try - dt
            step[i] = h
            error[i] = err_prev
            return
        t += h_try
        phi, s, smp0, rate0 = phi_next, s_next, smp1, rate1
        carried = carry and form == MERIDIONAL
        k0 = (k_end[0], smp1[UY], smp1[UZ], k_end[3], k_end[4], k_end[5])
    out = _to_cartesian((form, phi, s[0], 0.0, 0.0, 0.0), s, smp0, 0.0)
    if t_reached[i] < dt:  # paused: the next pass starts from the chamber-frame state
        for k in range(6):
            state[k, i] = out[k]
    else:
        _remember_next(memo, state, i, form, phi, s, smp0, rate0, out)
        lead[i] = 0.0
    step[i] = h
    error[i] = err_prev


@tracer_jit
def _record_bounce(i, which, t, contact, after, rebounds, steps, rejected, bounce_count,
                   bounce_t, bounce_data):
    """Particle i's rebound at time offset t (s) into the call's record: bounce_data row =
    chamber-frame state at contact (x m, v m/s), velocity after (m/s, from the state `after`),
    boundary code, earlier rebounds, accepted and rejected steps so far."""
    k = bounce_count[i]
    bounce_t[i, k] = t
    for j in range(6):
        bounce_data[i, k, j] = contact[j]
    bounce_data[i, k, 6], bounce_data[i, k, 7], bounce_data[i, k, 8] = after[3], after[4], \
        after[5]
    bounce_data[i, k, 9], bounce_data[i, k, 10] = which, rebounds[i]
    bounce_data[i, k, 11], bounce_data[i, k, 12] = steps[i], rejected[i]
    bounce_count[i] = k + 1
    rebounds[i] += 1


@tracer_jit
def _first_crossing(kind, prm, tab, g, coef, c, lam, fr, h, f1, s, e, r_wall, z_head, length,
                    walls):
    """The earliest boundary crossed by the step of length h from s to e (states of frame fr):
    (step length to it (s), its code, the state on it and the gas sample there), or code
    INVALID if it cannot be put on the boundary. On a wall that rebounds the point is the last
    one found inside it (within the located bracket), so that the reflected particle starts
    inside."""
    form = fr[0]
    best, best_lo, which = h, h, ALIVE
    for b in (WALL, HEADWALL, EXIT):
        if _boundary(b, form, e, r_wall, z_head, length) >= 0.0:
            lo, hb = _locate(kind, prm, tab, g, coef, c, lam, fr, h, f1, s, b, r_wall, z_head,
                             length)
            if hb <= best:
                best, best_lo, which = hb, lo, b
    if which != EXIT and rebounds_at(walls, which == HEADWALL):
        best = best_lo
    on = _step_from(kind, prm, tab, g, coef, c, lam, fr, best, f1, s)
    scale = r_wall * r_wall if which == WALL else length
    if not (_finite(on) and abs(_boundary(which, form, on, r_wall, z_head, length))
            <= 1e-9 * scale):
        which = INVALID
    return best, which, on, flow_sample(kind, prm, tab, g, form, on[0], on[1], on[2])


@tracer_jit
def _finite(e):
    for k in range(6):
        if not math.isfinite(e[k]):
            return False
    return True


@tracer_jit
def _finish(i, which, t, e, status, event_t, event_state):
    """Record particle i's event: status code, time offset t (s), state e (x, v)."""
    status[i] = which
    event_t[i] = t
    for k in range(6):
        event_state[k, i] = e[k]


@njit(parallel=True, cache=True, nogil=True)
def advance_kernel(kind, prm, tab, g, c, walls, state, memo, lead, diameter, density, step,
                   error, steps, rejected, rebounds, n, dt, t_start, status, event_t,
                   event_state, outcome, guard, t_reached, bounce_count, bounce_t, bounce_data):
    """Advance particles [0, n) from time offset t_start (s; those at dt or beyond are
    skipped) to dt seconds; finished ones get a status and event data (time offset from the
    call's start, s; state at the event) and, at a wall, the wall model's `outcome` and Zeno
    `guard` (engine.walls). A particle's rebounds go into bounce_t / bounce_data (k, slots)
    by `_record_bounce`; one that fills its slots pauses there, alive, with t_reached (s) <
    dt, to go on in another call (otherwise t_reached = dt). Per particle, `step` (s; 0 = not
    started) and `error` carry the controller's state across calls; `steps` and `rejected`
    count its accepted and rejected steps, `rebounds` its rebounds."""
    for i in prange(n):
        if t_start[i] < dt:
            status[i] = ALIVE
            t_reached[i] = dt
            bounce_count[i] = 0
            _advance_one(kind, prm, tab, g, c, walls, state, memo, lead, i, diameter[i],
                         density[i], dt, t_start[i], step, error, steps, rejected, rebounds,
                         status, event_t, event_state, outcome, guard, t_reached, bounce_count,
                         bounce_t, bounce_data)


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
        smp = flow_sample(kind, prm, tab, g, CARTESIAN, state[0, i], state[1, i], state[2, i])
        out[0, i], out[1, i], out[2, i] = _acceleration(
            smp, coef, c, smp[UX] - state[3, i], smp[UY] - state[4, i], smp[UZ] - state[5, i])

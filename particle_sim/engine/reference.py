"""Independent reference trajectories: scipy's Radau IIA (implicit, order 5; or another
solve_ivp method) on the particle ODE.

The oracle for the tracer's accuracy claims. It shares nothing with the tracer's integrator: the
right-hand side is x' = v, v' = drag_rate (u - v) + other_acceleration (`physics.forces`, thesis
ch. 2) with the gas from the exact flow profiles (`flows`, not the tracer's table), integrated by
`scipy.integrate.solve_ivp` with the boundaries as terminal events. `form='cartesian'` integrates
(x, y, z, v) in the chamber frame; `form='meridional'` the cylindrical equations of thesis Table
2-2, (r, theta, z, v_r, v_theta, v_z) with r'' = a_r + v_theta^2 / r and v_theta' = a_theta -
v_r v_theta / r, which spend no steps on the swirl (for particles that stay off the axis). It is
slow (one Python call per evaluation): a few particles at a time, in tests and benchmarks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.integrate import solve_ivp

from ..flows.axisymmetric import (
    G_XX,
    LAP_X,
    N_SAMPLE,
    UX,
    UY,
    UZ,
    cartesian_sample,
    meridional_sample,
)
from ..flows.bidirectional_vortex import bv_profile
from ..flows.solid_rocket_motor import srm_profile
from ..physics.forces import GX, GY, GZ, drag_rate, other_acceleration, particle_coefficients
from . import stepper
from .events import EVENT_TYPES


@njit(cache=True)
def _si(nd, g):
    """A nondimensional sample (the slots of `flows.axisymmetric`) as a float64 array in SI:
    m/s, 1/s, 1/(m s)."""
    a, u = g[stepper.RADIUS], g[stepper.VELOCITY]
    smp = np.empty(N_SAMPLE)
    for k in range(N_SAMPLE):
        smp[k] = nd[k] * (u if k < G_XX else u / a if k < LAP_X else u / (a * a))
    return smp


@njit(cache=True)
def _derivative(kind, prm, g, coef, c, y):
    """(x', v') (m/s, m/s^2) at y = (x, v) SI, the gas from the exact profiles."""
    a = g[stepper.RADIUS]
    xs, ys, zs = y[0] / a, y[1] / a, y[2] / a
    s = xs * xs + ys * ys
    prof = bv_profile(s, prm) if kind == stepper.KIND_BV else srm_profile(s, prm)
    nd = cartesian_sample(xs, ys, zs, prof)
    smp = _si(nd, g)
    wx, wy, wz = smp[UX] - y[3], smp[UY] - y[4], smp[UZ] - y[5]
    lam = drag_rate(coef, c, wx, wy, wz)
    ax, ay, az = other_acceleration(coef, c, smp, wx, wy, wz, c[GX], c[GY], c[GZ])
    out = np.empty(6)
    out[0], out[1], out[2] = y[3], y[4], y[5]
    out[3], out[4], out[5] = lam * wx + ax, lam * wy + ay, lam * wz + az
    return out


@njit(cache=True)
def _meridional_derivative(kind, prm, g, coef, c, y):
    """(r', theta', z', v_r', v_theta', v_z') at y = (r, theta, z, v_r, v_theta, v_z) SI (thesis
    Table 2-2): the forces in the local basis, gravity turned by theta, the gas from the exact
    profiles."""
    a = g[stepper.RADIUS]
    r, theta = y[0], y[1]
    rs, zs = r / a, y[2] / a
    prof = bv_profile(rs * rs, prm) if kind == stepper.KIND_BV else srm_profile(rs * rs, prm)
    nd = meridional_sample(rs, zs, prof)
    smp = _si(nd, g)
    wr, wt, wz = smp[UX] - y[3], smp[UY] - y[4], smp[UZ] - y[5]
    ct, st = np.cos(theta), np.sin(theta)
    gr, gt = c[GX] * ct + c[GY] * st, c[GY] * ct - c[GX] * st
    lam = drag_rate(coef, c, wr, wt, wz)
    ar, at, az = other_acceleration(coef, c, smp, wr, wt, wz, gr, gt, c[GZ])
    out = np.empty(6)
    out[0], out[1], out[2] = y[3], y[4] / r, y[5]
    out[3] = lam * wr + ar + y[4] * y[4] / r
    out[4] = lam * wt + at - y[3] * y[4] / r
    out[5] = lam * wz + az
    return out


def _to_meridional(y: np.ndarray) -> np.ndarray:
    """(x, v) SI -> (r, theta, z, v_r, v_theta, v_z)."""
    r, theta = np.hypot(y[0], y[1]), np.arctan2(y[1], y[0])
    ct, st = np.cos(theta), np.sin(theta)
    return np.array([r, theta, y[2], ct * y[3] + st * y[4], ct * y[4] - st * y[3], y[5]])


def _to_cartesian(m: np.ndarray) -> np.ndarray:
    """(r, theta, z, v_r, v_theta, v_z) (..., 6) -> (x, v) SI."""
    r, theta, z, vr, vt, vz = np.moveaxis(np.asarray(m, float), -1, 0)
    ct, st = np.cos(theta), np.sin(theta)
    return np.stack([r * ct, r * st, z, ct * vr - st * vt, st * vr + ct * vt, vz], axis=-1)


@dataclass
class ReferenceTrajectory:
    """A solve_ivp solution: `t` (s) and `state` (k, 6) SI at the requested times before the
    fate (every step's end if no times were requested), the `fate` ('alive' at t_end or an event
    type), its time `t_fate` (s) and `state_fate` (6,), the solver's `steps` and `nfev`."""

    t: np.ndarray
    state: np.ndarray
    fate: str
    t_fate: float
    state_fate: np.ndarray
    steps: int
    nfev: int


def reference_trajectory(sim, position, velocity, diameter: float, density: float,
                         t_end: float, times=None, rtol: float = 1e-11,
                         method: str = 'Radau', form: str = 'cartesian') -> ReferenceTrajectory:
    """Integrate one particle of `sim`'s scenario (position m, velocity m/s, diameter m,
    density kg/m^3) from 0 to t_end (s) or its fate with solve_ivp's `method` (Radau; the
    benchmarks also time DOP853) in `form` 'cartesian' or 'meridional' (off the axis only).
    Error weights: positions by `rtol` a (theta by `rtol`), velocities by `rtol` U (plus `rtol`
    relative), the tracer's scales. States are returned as (x, v) SI. Raises RuntimeError if
    the solver fails."""
    if form not in ('cartesian', 'meridional'):
        raise ValueError(f"form must be 'cartesian' or 'meridional', got {form!r}")
    meridional = form == 'meridional'
    g, c = sim._g, sim._c
    kind, prm = sim._kind, sim._prm
    coef = np.array(particle_coefficients(float(diameter), float(density), c))
    a, length = g[stepper.RADIUS], g[stepper.LENGTH]
    r_wall = g[stepper.WALL_RADIUS] - g[stepper.SURFACE_CONTACT] * 0.5 * diameter
    z_head = g[stepper.SURFACE_CONTACT] * 0.5 * diameter  # the headwall's contact plane

    def rhs(_t, y):
        if meridional:
            return _meridional_derivative(kind, prm, g, coef, c, y)
        return _derivative(kind, prm, g, coef, c, y)

    def wall(_t, y):
        if meridional:
            return y[0] / r_wall - 1.0
        return (y[0] * y[0] + y[1] * y[1]) / (r_wall * r_wall) - 1.0

    def headwall(_t, y):
        return (z_head - y[2]) / a

    def exit_plane(_t, y):
        return (y[2] - length) / a

    events = (wall, headwall, exit_plane)
    for ev in events:
        ev.terminal, ev.direction = True, 1.0
    y0 = np.concatenate([np.asarray(position, float), np.asarray(velocity, float)])
    scale = np.array([a, a, a] + [max(g[stepper.VELOCITY], 1e-12)] * 3)
    if meridional:
        y0 = _to_meridional(y0)
        scale[1] = 1.0
    # an explicit method's trial step far beyond a stiff particle's stability limit overflows
    # its stages; solve_ivp rejects it and retries shorter
    with np.errstate(over='ignore', invalid='ignore'):
        sol = solve_ivp(rhs, (0.0, t_end), y0, method=method, rtol=rtol, atol=rtol * scale,
                        events=events, dense_output=times is not None)
    if not sol.success:
        raise RuntimeError(f'{method} reference failed: {sol.message}')
    fate, t_fate, y_fate = 'alive', float(sol.t[-1]), sol.y[:, -1]
    for code, t_ev, y_ev in zip((stepper.WALL, stepper.HEADWALL, stepper.EXIT), sol.t_events,
                                sol.y_events, strict=True):
        if len(t_ev):
            fate, t_fate, y_fate = EVENT_TYPES[code], float(t_ev[0]), y_ev[0]
    if times is None:
        t, state = sol.t, sol.y.T.copy()
    else:
        t = np.asarray([u for u in times if u <= t_fate], float)
        state = sol.sol(t).T if len(t) else np.zeros((0, 6))
    y_fate = np.asarray(y_fate, float)
    if meridional:
        state, y_fate = _to_cartesian(state).reshape(-1, 6), _to_cartesian(y_fate)
    return ReferenceTrajectory(t=t, state=state, fate=fate, t_fate=t_fate, state_fate=y_fate,
                               steps=len(sol.t) - 1, nfev=int(sol.nfev))

"""The compiled baseline of the tracer benchmark: a plain numba RK4 of the drag-only equations.

    x' = v,   v' = f (u(x) - v) / tau_p,   tau_p = rho_p D^2 / (18 mu)     (thesis eq. 2.20)

with f = 1 (Stokes) or f = 1 + 0.15 Re^0.687, Re = rho_f D |u - v| / mu (Schiller–Naumann,
eq. 2.23). The gas velocity u(x) is the engine's own compiled flow function
`stepper.flow_velocity` (the same formulas and profile table the tracer reads). Classic RK4 at a
fixed step h: no events, no boundary checks, no error control, one `prange` over the particles,
each taking all its steps inside the kernel: the cheapest compiled integration of the same flow,
the yardstick of SPEC §7's per-step targets.

Explicit RK4 is stable only for h f / tau_p < ~2.78, so h must come from the stiffest particle
(`stable_step`); a run whose result is not finite is not a valid timing (`rk4_drag` says so).
The drag is inlined at numba's IR level (`inline='always'`): left to LLVM, the call is not
inlined and the step costs twice as much. Compiled in memory, not cached: numba's cache would
not see a change in the engine's flow function, which the kernel compiles in.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from particle_sim.engine.stepper import flow_velocity

RK4_STABILITY = 2.785  # |h lambda| at the edge of RK4's stability interval on the real axis


@njit(fastmath=False, inline='always')
def drag_acceleration(kind, prm, tab, g, inv_tau, re_per_speed, schiller, x, y, z, vx, vy, vz):
    """dv/dt (m/s^2) of drag alone at the state (x, v) (m, m/s); inv_tau = 1/tau_p (1/s),
    re_per_speed = rho_f D / mu (s/m), schiller: Schiller–Naumann factor if true, else Stokes."""
    ux, uy, uz = flow_velocity(kind, prm, tab, g, x, y, z)
    wx, wy, wz = ux - vx, uy - vy, uz - vz
    rate = inv_tau
    if schiller:
        re = re_per_speed * math.sqrt(wx * wx + wy * wy + wz * wz)
        rate *= 1.0 + 0.15 * re**0.687
    return rate * wx, rate * wy, rate * wz


@njit(parallel=True, fastmath=False)
def _rk4_kernel(kind, prm, tab, g, state, inv_tau, re_per_speed, schiller, h, steps):
    for i in prange(state.shape[1]):
        x, y, z = state[0, i], state[1, i], state[2, i]
        vx, vy, vz = state[3, i], state[4, i], state[5, i]
        k, r = inv_tau[i], re_per_speed[i]
        hh, h6 = 0.5 * h, h / 6.0
        for _ in range(steps):
            a1x, a1y, a1z = drag_acceleration(kind, prm, tab, g, k, r, schiller,
                                              x, y, z, vx, vy, vz)
            v2x, v2y, v2z = vx + hh * a1x, vy + hh * a1y, vz + hh * a1z
            a2x, a2y, a2z = drag_acceleration(kind, prm, tab, g, k, r, schiller,
                                              x + hh * vx, y + hh * vy, z + hh * vz,
                                              v2x, v2y, v2z)
            v3x, v3y, v3z = vx + hh * a2x, vy + hh * a2y, vz + hh * a2z
            a3x, a3y, a3z = drag_acceleration(kind, prm, tab, g, k, r, schiller,
                                              x + hh * v2x, y + hh * v2y, z + hh * v2z,
                                              v3x, v3y, v3z)
            v4x, v4y, v4z = vx + h * a3x, vy + h * a3y, vz + h * a3z
            a4x, a4y, a4z = drag_acceleration(kind, prm, tab, g, k, r, schiller,
                                              x + h * v3x, y + h * v3y, z + h * v3z,
                                              v4x, v4y, v4z)
            x += h6 * (vx + 2.0 * (v2x + v3x) + v4x)
            y += h6 * (vy + 2.0 * (v2y + v3y) + v4y)
            z += h6 * (vz + 2.0 * (v2z + v3z) + v4z)
            vx += h6 * (a1x + 2.0 * (a2x + a3x) + a4x)
            vy += h6 * (a1y + 2.0 * (a2y + a3y) + a4y)
            vz += h6 * (a1z + 2.0 * (a2z + a3z) + a4z)
        state[0, i], state[1, i], state[2, i] = x, y, z
        state[3, i], state[4, i], state[5, i] = vx, vy, vz


def drag_coefficients(diameter: np.ndarray, density: np.ndarray, viscosity: float,
                      gas_density: float) -> tuple[np.ndarray, np.ndarray]:
    """(1/tau_p in 1/s, rho_f D / mu in s/m) per particle; D m, rho_p kg/m^3, mu Pa s."""
    inv_tau = 18.0 * viscosity / (density * diameter * diameter)
    return inv_tau, gas_density * diameter / viscosity


def stable_step(inv_tau: np.ndarray, margin: float = 0.5) -> float:
    """A fixed step (s) at `margin` of RK4's stability limit for the stiffest particle (largest
    inv_tau, 1/s); the margin leaves room for a Schiller–Naumann factor up to 1/margin."""
    return margin * RK4_STABILITY / float(np.max(inv_tau))


def rk4_drag(sim, state: np.ndarray, inv_tau: np.ndarray, re_per_speed: np.ndarray,
             schiller: bool, h: float, steps: int) -> np.ndarray:
    """Advance the states (6, n) SI in place by `steps` RK4 steps of h (s) in the flow of the
    `Simulation` sim; returns state. Raises FloatingPointError if a result is not finite."""
    _rk4_kernel(sim._kind, sim._prm, sim._tab, sim._g, state, inv_tau, re_per_speed,
                bool(schiller), float(h), int(steps))
    if not np.isfinite(state).all():
        raise FloatingPointError(f'RK4 baseline diverged at h = {h:g} s: not a valid timing')
    return state

"""The forces of thesis chapter 2 on a small sphere, in Cartesian vector form (SI units).

With m_p = rho_p V_p, V_p = pi D^3 / 6, the effective inertia m_eff = (rho_p + C_m rho_f) V_p
(virtual-mass reaction moved to the left, eq. 2.41, C_m = 0.5 when virtual mass is on) and the
fluid's material derivative Du/Dt = (grad u) u (steady flow), the particle obeys

    m_eff dv/dt = 3 pi mu D f (u - v)                    drag, eq. 2.20 (f: Stokes 1, eq. 2.23)
                + (mu pi D^3 / 8) lap u                  Faxen, eq. 2.24
                + C_m rho_f V_p Du/Dt                    virtual mass (fluid part), eq. 2.41
                + rho_f V_p Du/Dt                        pressure gradient and shear, eq. 2.56-2.57
                + 1.61 D^2 sqrt(mu rho_f / |w|) (u - v) x w   Saffman lift, eq. 2.48, w = curl u
                + (rho_p - rho_f) V_p g                  gravity, buoyancy-corrected

The hydrostatic part -rho_f g of eq. 2.57's pressure gradient is lumped with gravity (it is
buoyancy), so each switch removes one physical effect. Magnus lift (eq. 2.45) needs the particle
spin, which the thesis leaves out; so does this model.

`force_constants` packs the scenario into a float64 array for the numba kernels;
`particle_coefficients` turns it into the per-particle factors of each term; the engine calls
`drag_rate` and `other_acceleration`, and `force_breakdown` reports each force in newtons.
"""

from __future__ import annotations

import math

import numpy as np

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
    UX,
    UY,
    UZ,
)
from ..kernel_cache import tracer_jit
from .parameters import VIRTUAL_MASS_COEFFICIENT, Scenario
from .powers import power_tables, table_power

# Layout of the constants array handed to the numba kernels.
MU, RHO_F, C_M, DRAG, SCHILLER, FAXEN, PRESSURE, SAFFMAN, GRAVITY, GX, GY, GZ = range(12)
N_CONSTANTS = 12

FORCE_NAMES = ('drag', 'faxen', 'virtual_mass', 'pressure_gradient', 'saffman', 'gravity')


def force_constants(sc: Scenario) -> np.ndarray:
    """The scenario's gas properties, force switches and gravity vector as a float64 array."""
    p = sc.params
    c = np.zeros(N_CONSTANTS)
    c[MU] = sc.viscosity
    c[RHO_F] = sc.gas_density
    c[C_M] = VIRTUAL_MASS_COEFFICIENT if p['forces.virtual_mass'] else 0.0
    c[DRAG] = float(p['forces.drag'])
    c[SCHILLER] = float(p['forces.drag_law'] == 'schiller_naumann')
    c[FAXEN] = float(p['forces.faxen'])
    c[PRESSURE] = float(p['forces.pressure_gradient'])
    c[SAFFMAN] = float(p['forces.saffman'])
    c[GRAVITY] = float(p['forces.gravity'])
    c[GX:GZ + 1] = p['gravity']
    return c


# Slots of the per-particle coefficients (`particle_coefficients`).
INV_TAU, RE_PER_SPEED, FAXEN_FACTOR, FLUID_FACTOR, GRAVITY_FACTOR, SAFFMAN_FACTOR = range(6)


@tracer_jit
def particle_coefficients(diameter, density, c):
    """Per-particle factors (SI), in the slots above: 1/tau_eff (1/s), Re_r per m/s of slip,
    and the Faxen, fluid-acceleration, gravity and Saffman factors such that each term's
    acceleration is its factor times its vector."""
    mu = c[MU]
    rho_f = c[RHO_F]
    rho_eff = density + c[C_M] * rho_f
    inv_tau = c[DRAG] * 18.0 * mu / (rho_eff * diameter * diameter)
    re_per_speed = rho_f * diameter / mu
    faxen = c[FAXEN] * 0.75 * mu / rho_eff
    fluid_acc = (c[C_M] + c[PRESSURE]) * rho_f / rho_eff
    gravity = c[GRAVITY] * (density - rho_f) / rho_eff
    saffman = c[SAFFMAN] * 1.61 * math.sqrt(mu * rho_f) * 6.0 / (math.pi * diameter * rho_eff)
    return inv_tau, re_per_speed, faxen, fluid_acc, gravity, saffman


# Re^0.687 as (Re^2)^0.3435 (`powers`): five drag rates a tracer step.
SN_POWER = '0.3435'
_SN_A = float(SN_POWER)
_SN_SCALE, _SN_MANTISSA, _SN_INVERSE, _SN_SERIES = power_tables(SN_POWER)


@tracer_jit(inline='always')
def drag_factor(re2, schiller):
    """f = C_D Re / 24 from Re^2: 1 (Stokes) or 1 + 0.15 Re^0.687 (Schiller-Naumann, eq. 2.23),
    the power from tables (`physics.powers`: no square root of the slip speed, no exp or log)."""
    if schiller > 0.0 and re2 > 0.0:
        return 1.0 + 0.15 * table_power(re2, _SN_A, _SN_SCALE, _SN_MANTISSA, _SN_INVERSE,
                                        _SN_SERIES)
    return 1.0


@tracer_jit(inline='always')
def drag_rate(coef, c, wx, wy, wz):
    """f / tau_eff (1/s) for the slip velocity (wx, wy, wz) = u - v, m/s."""
    k = coef[RE_PER_SPEED]
    return coef[INV_TAU] * drag_factor(k * k * (wx * wx + wy * wy + wz * wz), c[SCHILLER])


@tracer_jit
def drag_slope(coef, rate):
    """d(f |w|)/d|w| / tau_eff (1/s) from the drag rate f / tau_eff (1/s) at the same slip: the
    drag deceleration's rate of change with the slip speed, f / tau_eff (Stokes) or
    (1 + 1.687 * 0.15 Re^0.687) / tau_eff (Schiller-Naumann)."""
    return rate + 0.687 * (rate - coef[INV_TAU])


@tracer_jit(inline='always')
def other_acceleration(coef, c, sample, wx, wy, wz, gx, gy, gz):
    """Acceleration (m/s^2) of every force except drag, in the basis of `sample` (u, G
    row-major, lap u, SI; the slots of `flows.axisymmetric`): (wx, wy, wz) = u - v and the
    gravity vector (gx, gy, gz) (m/s^2) in that basis. Every term is a vector built from
    these, so it holds in any orthonormal basis (Cartesian, or the local cylindrical one)."""
    ux, uy, uz = sample[UX], sample[UY], sample[UZ]
    g_xx, g_xy, g_xz = sample[G_XX], sample[G_XY], sample[G_XZ]
    g_yx, g_yy, g_yz = sample[G_YX], sample[G_YY], sample[G_YZ]
    g_zx, g_zy, g_zz = sample[G_ZX], sample[G_ZY], sample[G_ZZ]
    faxen, gravity = coef[FAXEN_FACTOR], coef[GRAVITY_FACTOR]
    ax = faxen * sample[LAP_X] + gravity * gx
    ay = faxen * sample[LAP_Y] + gravity * gy
    az = faxen * sample[LAP_Z] + gravity * gz
    fluid = coef[FLUID_FACTOR]
    if fluid != 0.0:  # Du/Dt = G u (steady flow)
        ax += fluid * (g_xx * ux + g_xy * uy + g_xz * uz)
        ay += fluid * (g_yx * ux + g_yy * uy + g_yz * uz)
        az += fluid * (g_zx * ux + g_zy * uy + g_zz * uz)
    if coef[SAFFMAN_FACTOR] != 0.0:
        ox = g_zy - g_yz
        oy = g_xz - g_zx
        oz = g_yx - g_xy
        norm = math.sqrt(math.sqrt(ox * ox + oy * oy + oz * oz))
        if norm > 0.0:
            k = coef[SAFFMAN_FACTOR] / norm
            ax += k * (wy * oz - wz * oy)
            ay += k * (wz * ox - wx * oz)
            az += k * (wx * oy - wy * ox)
    return ax, ay, az


def force_breakdown(sc: Scenario, u: np.ndarray, grad: np.ndarray, lap: np.ndarray,
                    velocity: np.ndarray, diameter: np.ndarray, density: np.ndarray
                    ) -> dict[str, np.ndarray]:
    """Each force of the module docstring, in newtons, at N particle states.

    `u` (N,3) m/s, `grad` (N,3,3) 1/s, `lap` (N,3) 1/(m s): the gas at the particles;
    `velocity` (N,3) m/s, `diameter`, `density` (N,) m and kg/m^3. Switched-off forces are zero.
    Also returns 're_r' (N,), the relative Reynolds number (eq. 2.22), and 'acceleration' (N,3),
    dv/dt. The virtual-mass force is the full C_m rho_f V_p (Du/Dt - dv/dt) of eq. 2.41.
    """
    c = force_constants(sc)
    n = len(diameter)
    d = np.broadcast_to(np.asarray(diameter, float), (n,))
    rho_p = np.broadcast_to(np.asarray(density, float), (n,))
    volume = math.pi * d**3 / 6.0
    rho_f, mu = c[RHO_F], c[MU]
    slip = u - velocity
    re = rho_f * d * np.linalg.norm(slip, axis=1) / mu
    f = np.where(c[SCHILLER] > 0, 1.0 + 0.15 * re**0.687, 1.0)
    du_dt = np.einsum('nij,nj->ni', grad, u)
    vort = np.stack([grad[:, 2, 1] - grad[:, 1, 2], grad[:, 0, 2] - grad[:, 2, 0],
                     grad[:, 1, 0] - grad[:, 0, 1]], axis=1)
    vnorm = np.linalg.norm(vort, axis=1)
    with np.errstate(divide='ignore', invalid='ignore'):
        saff_k = np.where(vnorm > 0, 1.61 * d**2 * np.sqrt(mu * rho_f / vnorm), 0.0)
    forces = {
        'drag': c[DRAG] * (3 * math.pi * mu * d * f)[:, None] * slip,
        'faxen': c[FAXEN] * (mu * math.pi * d**3 / 8)[:, None] * lap,
        'pressure_gradient': c[PRESSURE] * (rho_f * volume)[:, None] * du_dt,
        'saffman': c[SAFFMAN] * saff_k[:, None] * np.cross(slip, vort),
        'gravity': c[GRAVITY] * ((rho_p - rho_f) * volume)[:, None] * c[GX:GZ + 1],
    }
    vm_fluid = (c[C_M] * rho_f * volume)[:, None] * du_dt
    m_eff = (rho_p + c[C_M] * rho_f) * volume
    accel = (sum(forces.values()) + vm_fluid) / m_eff[:, None]
    forces['virtual_mass'] = (c[C_M] * rho_f * volume)[:, None] * (du_dt - accel)
    forces['re_r'] = re
    forces['acceleration'] = accel
    return forces

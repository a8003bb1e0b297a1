"""The Cartesian force model against the thesis's cylindrical equations of motion (Table 2-2).

The oracle here is written independently of `physics.forces`: it takes the flow's cylindrical
components u_r, u_theta, u_z at theta = 0 (point (r, 0, z): u_r = u_x, u_theta = u_y), their r and
z derivatives by central finite differences, and evaluates r_ddot, theta_ddot, z_ddot of thesis
Table 2-2 (eqs 2.62-2.64) with the misprints corrected (docs/FORCES.md). The engine's Cartesian
dv/dt is converted with r_ddot = a.e_r + r thetadot^2,
theta_ddot = (a.e_theta - 2 rdot thetadot) / r, z_ddot = a_z. Each printed (uncorrected) form
is then shown to disagree with the engine.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from particle_sim.engine.simulation import Simulation
from particle_sim.physics.parameters import VIRTUAL_MASS_COEFFICIENT, scenario

H1 = 1e-5  # first derivatives, central 2nd order (nondimensional step)
H2 = 1e-4  # second derivatives, central 5-point
RTOL = 1e-6
FORCES = ('drag', 'faxen', 'virtual_mass', 'pressure_gradient', 'saffman', 'gravity')
G_THESIS = [0.0, 0.0, -9.81]
G_TRANSVERSE = [5.886, -7.848, 0.0]  # |g| = 9.81, perpendicular to the chamber axis


def make_scenario(kind: str, drag_law: str = 'schiller_naumann', gravity=G_THESIS,
                  only: str | None = None):
    """BV reference or SRM reference (eps = 0.001); `only` leaves just that force on."""
    o = {'chamber': kind, 'forces.drag_law': drag_law, 'gravity': list(gravity)}
    if kind == 'srm':
        o['srm.epsilon'] = 0.001
    if only is not None:
        for name in FORCES:
            o[f'forces.{name}'] = name == only
    return scenario(o)


def cylindrical_flow(sim, rn: np.ndarray, zn: np.ndarray) -> dict[str, np.ndarray]:
    """Nondimensional (u_r, u_theta, u_z) (N,3) at (r, z) = (rn, zn) a and their r, z
    derivatives (1st, 2nd) by FD, in units of the chamber's a and velocity scale."""
    a, vs = sim.scenario.radius, sim.scenario.velocity_scale

    def vel(dr=0.0, dz=0.0):
        pts = np.stack([rn + dr, np.zeros_like(rn), zn + dz], axis=1)
        return sim.gas_velocity(pts * a) / vs  # the flow's velocity at theta = 0

    u0 = vel()
    out = {'u': u0,
           'dr': (vel(dr=H1) - vel(dr=-H1)) / (2 * H1),
           'dz': (vel(dz=H1) - vel(dz=-H1)) / (2 * H1)}
    for key, arg in (('drr', 'dr'), ('dzz', 'dz')):
        f = {k: vel(**{arg: k * H2}) for k in (-2, -1, 1, 2)}
        out[key] = (-f[2] + 16 * f[1] - 30 * u0 + 16 * f[-1] - f[-2]) / (12 * H2**2)
    return out


def oracle(sc, r, theta, z, rdot, thetadot, zdot, diameter, rho_p, printed=frozenset()):
    """(r_ddot, theta_ddot, z_ddot) of thesis Table 2-2, corrected, SI; `printed` names the
    misprints to put back (see docs/FORCES.md)."""
    p = sc.params
    a, vs = sc.radius, sc.velocity_scale
    sim = Simulation(sc)
    q = cylindrical_flow(sim, r / a, z / a)
    u = q['u'] * vs
    du_dr, du_dz = q['dr'] * vs / a, q['dz'] * vs / a
    d2r, d2z = q['drr'] * vs / a**2, q['dzz'] * vs / a**2
    ur, ut, uz = u.T
    mu, rho_f = sc.viscosity, sc.gas_density
    cm = VIRTUAL_MASS_COEFFICIENT if p['forces.virtual_mass'] else 0.0
    vol = math.pi * diameter**3 / 6
    m_eff = (rho_p + cm * rho_f) * vol

    # slip u - v in (e_r, e_theta, e_z)
    sr, st, sz = ur - rdot, ut - r * thetadot, uz - zdot
    re = rho_f * diameter * np.sqrt(sr**2 + st**2 + sz**2) / mu
    f = 1 + 0.15 * re**0.687 if p['forces.drag_law'] == 'schiller_naumann' else np.ones_like(re)
    kd = float(p['forces.drag']) * 3 * math.pi * mu * diameter * f
    drag = np.stack([kd * sr, kd * st, kd * sz])

    # vector Laplacian, axisymmetric: scalar Laplacian minus u_r/r^2, u_theta/r^2
    scal = d2r + du_dr / r[:, None] + d2z
    lap = scal.T.copy()
    if 'faxen_r_scalar' not in printed:
        lap[0] -= ur / r**2
    if 'faxen_theta_scalar' not in printed:
        lap[1] -= ut / r**2
    faxen = float(p['forces.faxen']) * mu * math.pi * diameter**3 / 8 * lap

    # convective derivative of the steady gas, with -u_theta^2/r and +u_r u_theta/r
    dudt = np.stack([ur * du_dr[:, 0] + uz * du_dz[:, 0] - ut**2 / r,
                     ur * du_dr[:, 1] + uz * du_dz[:, 1] + ur * ut / r,
                     ur * du_dr[:, 2] + uz * du_dz[:, 2]])
    vm = cm * rho_f * vol * dudt
    press = float(p['forces.pressure_gradient']) * rho_f * vol * dudt
    if 'pressure_r_no_rho_f' in printed:
        press[0] /= rho_f
    if 'theta_no_fluid_acc' in printed:
        vm[1] = press[1] = 0.0

    # vorticity in cylindrical (d/dtheta = 0)
    om_r = -du_dz[:, 1]
    om_t = du_dz[:, 0] - du_dr[:, 2]
    om_z = du_dr[:, 1] + ut / r
    om_r_p = -du_dr[:, 1] if 'saffman_omega_r' in printed else om_r
    norm = np.sqrt(om_r_p**2 + om_t**2 + om_z**2)
    ks = float(p['forces.saffman']) * 1.61 * diameter**2 * np.sqrt(mu * rho_f / norm)
    saff = ks * np.stack([st * om_z - sz * om_t, sz * om_r - sr * om_z, sr * om_t - st * om_r_p])

    # buoyancy-corrected gravity, projected on e_r, e_theta
    gx, gy, gz = p['gravity']
    g = np.stack([gx * np.cos(theta) + gy * np.sin(theta),
                  -gx * np.sin(theta) + gy * np.cos(theta), np.full_like(theta, gz)])
    weight = rho_p if 'archimedes_sign' not in printed else rho_p + 2 * rho_f
    grav = float(p['forces.gravity']) * (weight - rho_f) * vol * g
    if 'no_gravity' in printed:
        grav = 0.0 * grav

    force = drag + faxen + vm + press + saff + grav
    kin_r = r * thetadot**2
    if 'lhs_r_thetadot' in printed:  # eq 2.61: rho_p V_p (r_ddot - r thetadot)
        kin_r = (rho_p * r * thetadot + cm * rho_f * r * thetadot**2) / (rho_p + cm * rho_f)
    r_dd = kin_r + force[0] / m_eff
    t_dd = -2 * rdot * thetadot / r + force[1] / (r * m_eff)
    z_dd = force[2] / m_eff
    return r_dd, t_dd, z_dd


def random_states(sc, n=40, seed=1):
    """Particle states away from the axis and the walls: (r, theta, z, rdot, thetadot, zdot, D,
    rho_p), SI, slip 5-50 % of the local gas speed in a random direction."""
    rng = np.random.default_rng(seed)
    a = sc.radius
    r = a * rng.uniform(0.15, 0.9, n)
    theta = rng.uniform(0, 2 * math.pi, n)
    z = a * rng.uniform(0.2, 0.9 * sc.length_ratio, n)
    sim = Simulation(sc)
    pts = np.stack([r * np.cos(theta), r * np.sin(theta), z], axis=1)
    u = sim.gas_velocity(pts)
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    slip = rng.uniform(0.05, 0.5, n)[:, None] * np.linalg.norm(u, axis=1)[:, None] * direction
    v = u - slip
    er = np.stack([np.cos(theta), np.sin(theta), np.zeros(n)], axis=1)
    et = np.stack([-np.sin(theta), np.cos(theta), np.zeros(n)], axis=1)
    rdot = np.sum(v * er, axis=1)
    thetadot = np.sum(v * et, axis=1) / r
    zdot = v[:, 2]
    diameter = 10 ** rng.uniform(-6, -4, n)
    rho_p = sc.gas_density * 10 ** rng.uniform(1, 4, n)
    return r, theta, z, rdot, thetadot, zdot, diameter, rho_p


def engine(sc, r, theta, z, rdot, thetadot, zdot, diameter, rho_p):
    """Engine dv/dt converted to (r_ddot, theta_ddot, z_ddot), and |dv/dt| (the scale)."""
    c, s = np.cos(theta), np.sin(theta)
    pos = np.stack([r * c, r * s, z], axis=1)
    vel = np.stack([rdot * c - r * thetadot * s, rdot * s + r * thetadot * c, zdot], axis=1)
    acc = Simulation(sc).acceleration(pos, vel, diameter, rho_p)
    a_r = acc[:, 0] * c + acc[:, 1] * s
    a_t = -acc[:, 0] * s + acc[:, 1] * c
    r_dd = a_r + r * thetadot**2
    t_dd = (a_t - 2 * rdot * thetadot) / r
    return (r_dd, t_dd, acc[:, 2]), np.linalg.norm(acc, axis=1)


def deviation(sc, printed=frozenset(), seed=1):
    """Per particle: |oracle - engine| over |dv/dt| ((r_ddot, r theta_ddot, z_ddot) compared),
    and per component (N,3)."""
    st = random_states(sc, seed=seed)
    (er, et, ez), scale = engine(sc, *st)
    orr, ot, oz = oracle(sc, *st, printed=printed)
    r = st[0]
    diff = np.stack([orr - er, r * (ot - et), oz - ez], axis=1) / scale[:, None]
    return np.linalg.norm(diff, axis=1), diff


CHAMBERS = ('bv', 'srm')


@pytest.mark.parametrize('kind', CHAMBERS)
@pytest.mark.parametrize('drag_law', ('stokes', 'schiller_naumann'))
@pytest.mark.parametrize('gravity', (G_THESIS, G_TRANSVERSE), ids=('g_axial', 'g_transverse'))
def test_all_forces_match_table_2_2(kind, drag_law, gravity):
    dev, _ = deviation(make_scenario(kind, drag_law, gravity))
    assert dev.max() < RTOL, dev.max()


@pytest.mark.parametrize('kind', CHAMBERS)
@pytest.mark.parametrize('force', FORCES)
def test_each_force_matches_table_2_2(kind, force):
    """One force at a time, so that a small force cannot hide behind drag."""
    for gravity in (G_THESIS, G_TRANSVERSE):
        sc = make_scenario(kind, gravity=gravity, only=force)
        dev, _ = deviation(sc)
        assert dev.max() < RTOL, (force, gravity, dev.max())
        if force != 'gravity':
            break


def test_transverse_gravity_has_theta_component():
    """With g perpendicular to the axis the gravity-only acceleration has e_r and e_theta parts,
    (rho_p - rho_f)/(rho_p + C_m rho_f) g, which the oracle reproduces."""
    sc = make_scenario('bv', gravity=G_TRANSVERSE, only='gravity')
    st = random_states(sc)
    (_, t_dd, _), scale = engine(sc, *st)
    r, rdot, thetadot, rho_p = st[0], st[3], st[4], st[7]
    a_t = r * t_dd + 2 * rdot * thetadot
    assert np.abs(a_t).max() > 1.0  # m/s^2
    rho_f = sc.gas_density
    expected = (rho_p - rho_f) / rho_p * 9.81  # C_m = 0: virtual mass off
    np.testing.assert_allclose(scale, expected, rtol=1e-12)


# --- the printed (uncorrected) forms disagree with the engine ------------------------------------

def _printed_effect(kind, misprint, only=None, gravity=G_THESIS, component=None):
    sc = make_scenario(kind, gravity=gravity, only=only)
    dev, diff = deviation(sc, printed=frozenset({misprint}))
    return np.abs(diff[:, component]).max() if component is not None else dev.max()


def test_printed_eq_2_61_r_thetadot():
    """Eq. 2.61 prints rho_p V_p (r_ddot - r thetadot): dimensionally wrong; in the BV, where
    thetadot ~ U/r is large, it changes r_ddot by many times |dv/dt| (all forces on)."""
    assert _printed_effect('bv', 'lhs_r_thetadot', component=0) > 1.0


def test_printed_pressure_term_r_without_rho_f():
    """Eq. 2.62 and Tables 2-1, 2-2 print the r-equation's pressure term as V_p(...) without
    rho_f: the pressure-gradient force along e_r is 1/rho_f times too large (BV rho_f = 4.8e-3
    kg/m^3: 207x; SRM rho_f = 0.3 kg/m^3: 2.3x the e_r part). With all forces on it changes
    dv/dt by up to 47 % in the BV."""
    assert _printed_effect('bv', 'pressure_r_no_rho_f', 'pressure_gradient', component=0) > 100
    assert _printed_effect('srm', 'pressure_r_no_rho_f', 'pressure_gradient', component=0) > 0.3
    assert _printed_effect('bv', 'pressure_r_no_rho_f', component=0) > 0.1


def test_printed_faxen_theta_scalar_laplacian():
    """Table 2-2 (y4) and eq. 2.26 print nabla^2 u_theta (scalar) for (nabla^2 u)_theta, missing
    -u_theta/r^2. In the BV's free-vortex region the vector Laplacian nearly vanishes, so the
    printed Faxen force along e_theta is wrong by more than the whole correct Faxen force."""
    assert _printed_effect('bv', 'faxen_theta_scalar', only='faxen', component=1) > 1.0


def test_printed_faxen_r_scalar_laplacian():
    """Eq. 2.25 prints nabla^2 u_r for (nabla^2 u)_r, missing -u_r/r^2 (eqs 2.62, Table 2-2
    have the vector form): matters in both chambers (u_r != 0)."""
    for kind in CHAMBERS:
        assert _printed_effect(kind, 'faxen_r_scalar', only='faxen', component=0) > 0.05, kind


def test_printed_saffman_omega_r():
    """Eqs 2.50-2.53, 2.61-2.64 and Tables 2-1, 2-2 print omega_r = (1/r) du_z/dtheta -
    du_theta/dr (in |curl u| and in the z bracket) instead of ... - du_theta/dz. In the BV,
    du_theta/dr != 0 while du_theta/dz = 0: Saffman's magnitude and axial part change."""
    assert _printed_effect('bv', 'saffman_omega_r', only='saffman') > 0.05
    # SRM: u_theta = 0, the misprint has no effect
    assert _printed_effect('srm', 'saffman_omega_r', only='saffman') < RTOL


def test_printed_theta_equation_2_63_without_fluid_acceleration():
    """Eq. 2.63 omits the virtual-mass and pressure terms of the theta equation (Tables 2-1, 2-2
    have them); in the BV, u_r u_theta / r + u_r du_theta/dr != 0."""
    assert _printed_effect('bv', 'theta_no_fluid_acc', 'pressure_gradient', component=1) > 0.03
    assert _printed_effect('bv', 'theta_no_fluid_acc', component=1) > 1e-5


def test_printed_table_2_2_without_gravity():
    """Tables 2-1, 2-2 and eqs 2.61-2.64 drop gravity, though eqs 2.57 and 2.60 carry it; in the
    SRM (U_w = 1 m/s) gravity is a large part of dv/dt."""
    assert _printed_effect('srm', 'no_gravity') > 0.03
    assert _printed_effect('bv', 'no_gravity', only='gravity', gravity=G_TRANSVERSE) > 0.99


def test_printed_eq_2_54_archimedes_sign():
    """Eq. 2.54 prints F_Arch = V_p grad P = -rho_f g V_p e_z: buoyancy pointing down. The
    engine's buoyancy-corrected gravity (rho_p - rho_f) V_p g disagrees by 2 rho_f / rho_p."""
    sc = make_scenario('srm', only='gravity')
    _, diff = deviation(sc, printed=frozenset({'archimedes_sign'}))
    st = random_states(sc)
    rho_ratio = sc.gas_density / st[7]
    np.testing.assert_allclose(np.abs(diff[:, 2]), 2 * rho_ratio / (1 - rho_ratio), rtol=1e-6)

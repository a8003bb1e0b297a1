"""physics.forces.force_breakdown (per-force newtons) against the integrator's acceleration."""

from __future__ import annotations

import math

import numpy as np
import pytest

from particle_sim.engine.simulation import Simulation
from particle_sim.physics.forces import FORCE_NAMES, force_breakdown
from particle_sim.physics.parameters import VIRTUAL_MASS_COEFFICIENT, scenario

SWITCHES = ('drag', 'faxen', 'virtual_mass', 'pressure_gradient', 'saffman', 'gravity')
CHAMBERS = ('bv', 'srm')


def make_scenario(kind, **forces):
    o = {'chamber': kind, 'gravity': [3.0, -4.0, -9.81]}
    o.update({f'forces.{k}': v for k, v in forces.items()})
    return scenario(o)


def states(sc, n=30, seed=3, r_range=(0.1, 0.9)):
    """Random particle states (positions m, velocities m/s, D m, rho_p kg/m^3)."""
    rng = np.random.default_rng(seed)
    a = sc.radius
    r = a * rng.uniform(*r_range, n)
    th = rng.uniform(0, 2 * math.pi, n)
    pos = np.stack([r * np.cos(th), r * np.sin(th), a * rng.uniform(0.2, 4.5, n)], axis=1)
    u = Simulation(sc).gas_velocity(pos)
    slip = rng.normal(size=(n, 3)) * 0.3 * np.linalg.norm(u, axis=1)[:, None]
    d = 10 ** rng.uniform(-6, -4, n)
    rho = sc.gas_density * 10 ** rng.uniform(1, 4, n)
    return pos, u - slip, d, rho


def breakdown(sc, pos, vel, d, rho):
    u, grad, lap = Simulation(sc).gas_sample(pos)
    return force_breakdown(sc, u, grad, lap, vel, d, rho)


def masses(sc, d, rho, virtual_mass=True):
    vol = math.pi * d**3 / 6
    cm = VIRTUAL_MASS_COEFFICIENT if virtual_mass else 0.0
    return rho * vol, (rho + cm * sc.gas_density) * vol


def assert_close(a, b, scale, rtol=1e-10):
    err = np.linalg.norm(np.atleast_2d(a - b), axis=-1) / scale
    assert err.max() < rtol, err.max()


@pytest.mark.parametrize('kind', CHAMBERS)
@pytest.mark.parametrize('drag_law', ('stokes', 'schiller_naumann'))
def test_sum_of_forces_over_mp_is_the_integrator_acceleration(kind, drag_law):
    sc = make_scenario(kind, drag_law=drag_law)
    pos, vel, d, rho = states(sc)
    acc = Simulation(sc).acceleration(pos, vel, d, rho)
    f = breakdown(sc, pos, vel, d, rho)
    m_p, _ = masses(sc, d, rho)
    total = sum(f[name] for name in FORCE_NAMES)
    scale = np.linalg.norm(acc, axis=1)
    assert_close(total / m_p[:, None], acc, scale)
    assert_close(f['acceleration'], acc, scale)


@pytest.mark.parametrize('kind', CHAMBERS)
@pytest.mark.parametrize('switch', SWITCHES)
def test_each_switch_removes_exactly_its_force(kind, switch):
    """Off: that force is zero, the others unchanged, and dv/dt changes by force / m_eff (for
    virtual mass, m_eff itself changes: m_p dv/dt = sum of the other forces + F_vm)."""
    on = make_scenario(kind)
    off = make_scenario(kind, **{switch: False})
    pos, vel, d, rho = states(on)
    f_on, f_off = breakdown(on, pos, vel, d, rho), breakdown(off, pos, vel, d, rho)
    a_on = Simulation(on).acceleration(pos, vel, d, rho)
    a_off = Simulation(off).acceleration(pos, vel, d, rho)
    assert np.all(f_off[switch] == 0.0)
    assert np.abs(f_on[switch]).max() > 0.0
    scale = np.linalg.norm(a_on, axis=1)
    m_p, m_eff = masses(on, d, rho)
    if switch == 'virtual_mass':
        # the fluid part C_m rho_f V_p Du/Dt goes, and the inertia drops to m_p
        others = sum(f_on[n] for n in FORCE_NAMES if n != 'virtual_mass')
        assert_close(a_off, others / m_p[:, None], scale)
        assert_close(a_on, (others + f_on['virtual_mass']) / m_p[:, None], scale)
        return
    for name in FORCE_NAMES:
        if name not in (switch, 'virtual_mass'):
            np.testing.assert_array_equal(f_on[name], f_off[name])
    assert_close(a_on - a_off, f_on[switch] / m_eff[:, None], scale)


@pytest.mark.parametrize('kind', CHAMBERS)
def test_relative_reynolds_number(kind):
    sc = make_scenario(kind)
    pos, vel, d, rho = states(sc)
    f = breakdown(sc, pos, vel, d, rho)
    u = Simulation(sc).gas_sample(pos)[0]  # the breakdown's own gas velocity
    expected = sc.gas_density * d * np.linalg.norm(u - vel, axis=1) / sc.viscosity
    np.testing.assert_allclose(f['re_r'], expected, rtol=1e-12)
    assert f['re_r'].max() > 0.1


@pytest.mark.parametrize('kind', CHAMBERS)
def test_stokes_and_schiller_naumann_drag_differ_by_f(kind):
    sn = make_scenario(kind, drag_law='schiller_naumann')
    st = make_scenario(kind, drag_law='stokes')
    pos, vel, d, rho = states(sn)
    f_sn, f_st = breakdown(sn, pos, vel, d, rho), breakdown(st, pos, vel, d, rho)
    factor = 1 + 0.15 * f_sn['re_r'] ** 0.687
    np.testing.assert_allclose(f_sn['drag'], factor[:, None] * f_st['drag'], rtol=1e-12)
    u = Simulation(st).gas_sample(pos)[0]  # the breakdown's own gas velocity
    np.testing.assert_allclose(f_st['drag'], 3 * math.pi * sn.viscosity * d[:, None] * (u - vel),
                               rtol=1e-12)
    assert factor.max() > 1.01


def test_saffman_zero_where_vorticity_vanishes():
    """Taylor-Culick (and viscous SRM) flow: curl u = (0, -2 r z Z'(r^2), 0) vanishes on the axis
    and at the headwall z = 0; the Saffman force is exactly zero there, not NaN."""
    for flow in ('taylor_culick', 'viscous'):
        sc = scenario({'chamber': 'srm', 'srm.flow': flow, 'gas.density': 0.3})
        rng = np.random.default_rng(5)
        n = 6
        pos = np.concatenate([np.stack([np.zeros(n), np.zeros(n), rng.uniform(0.02, 0.4, n)], 1),
                              np.stack([rng.uniform(-0.07, 0.07, n), rng.uniform(-0.07, 0.07, n),
                                        np.zeros(n)], 1)])
        u, grad, _ = Simulation(sc).gas_sample(pos)
        vort = np.stack([grad[:, 2, 1] - grad[:, 1, 2], grad[:, 0, 2] - grad[:, 2, 0],
                         grad[:, 1, 0] - grad[:, 0, 1]], 1)
        assert np.abs(vort).max() == 0.0
        vel = u + rng.normal(size=u.shape)
        f = breakdown(sc, pos, vel, np.full(2 * n, 2e-5), np.full(2 * n, 1000.0))
        assert np.all(np.isfinite(f['acceleration']))
        assert np.all(f['saffman'] == 0.0)
        # and nonzero off the axis
        g = breakdown(sc, pos + [0.03, 0.0, 0.1], vel, np.full(2 * n, 2e-5), np.full(2 * n, 1e3))
        assert np.linalg.norm(g['saffman'], axis=1).min() > 0.0


@pytest.mark.parametrize('kind', CHAMBERS)
def test_saffman_perpendicular_to_slip_and_vorticity(kind):
    sc = make_scenario(kind)
    pos, vel, d, rho = states(sc)
    u, grad, lap = Simulation(sc).gas_sample(pos)
    f = force_breakdown(sc, u, grad, lap, vel, d, rho)['saffman']
    slip = u - vel
    vort = np.stack([grad[:, 2, 1] - grad[:, 1, 2], grad[:, 0, 2] - grad[:, 2, 0],
                     grad[:, 1, 0] - grad[:, 0, 1]], 1)
    fn = np.linalg.norm(f, axis=1)
    assert fn.min() > 0
    for w in (slip, vort):
        cos = np.sum(f * w, axis=1) / (fn * np.linalg.norm(w, axis=1))
        assert np.abs(cos).max() < 1e-12
    # magnitude 1.61 D^2 sqrt(mu rho_f / |w|) |slip x w|
    wn = np.linalg.norm(vort, axis=1)
    mag = 1.61 * d**2 * np.sqrt(sc.viscosity * sc.gas_density / wn) * np.linalg.norm(
        np.cross(slip, vort), axis=1)
    np.testing.assert_allclose(fn, mag, rtol=1e-12)


@pytest.mark.parametrize('kind', CHAMBERS)
def test_faxen_uses_the_vector_laplacian(kind):
    """F = (mu pi D^3 / 8) lap u with the vector Laplacian: its e_r, e_theta parts are the scalar
    Laplacians of u_r, u_theta minus u_r/r^2, u_theta/r^2 (FD check of the Cartesian field)."""
    sc = make_scenario(kind)
    pos, vel, d, rho = states(sc, n=12)
    f = breakdown(sc, pos, vel, d, rho)['faxen']
    sim = Simulation(sc)
    h = 1e-4 * sc.radius
    lap = np.zeros_like(pos)
    u0 = sim.gas_velocity(pos)
    for j in range(3):  # Cartesian Laplacian of each Cartesian component = vector Laplacian
        e = np.zeros(3)
        e[j] = h
        fp = {k: sim.gas_velocity(pos + k * e) for k in (-2, -1, 1, 2)}
        lap += (-fp[2] + 16 * fp[1] - 30 * u0 + 16 * fp[-1] - fp[-2]) / (12 * h**2)
    expected = sc.viscosity * math.pi * d[:, None] ** 3 / 8 * lap
    scale = np.linalg.norm(expected, axis=1)
    assert_close(f, expected, scale, rtol=1e-5)
    # the scalar-Laplacian reading (no -u/r^2 in e_r, e_theta) is measurably different
    r = np.hypot(pos[:, 0], pos[:, 1])
    er = np.stack([pos[:, 0] / r, pos[:, 1] / r, 0 * r], 1)
    et = np.stack([-pos[:, 1] / r, pos[:, 0] / r, 0 * r], 1)
    ur, ut = np.sum(u0 * er, 1), np.sum(u0 * et, 1)
    extra = (ur[:, None] * er + ut[:, None] * et) / r[:, None] ** 2
    scalar_reading = expected + sc.viscosity * math.pi * d[:, None] ** 3 / 8 * extra
    assert (np.linalg.norm(scalar_reading - f, axis=1) / scale).max() > 0.05

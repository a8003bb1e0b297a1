"""The stepper against closed-form answers: settling in still gas, tracers following the gas."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from particle_sim.engine.simulation import Simulation
from particle_sim.physics.parameters import scenario

G = 9.81


def still_gas(**overrides):
    """An SRM chamber with U_w = 0: the gas is at rest everywhere."""
    params = {'chamber': 'srm', 'srm.wall_velocity': 0.0, 'gas.density': 1.2,
              'length_ratio': 200.0, 'forces.drag_law': 'stokes'}
    params.update(overrides)
    return scenario(params)


@pytest.mark.parametrize('diameter', [1e-6, 25e-6, 100e-6])
@pytest.mark.parametrize('virtual_mass', [True, False])
def test_settling_transient_is_exact(diameter, virtual_mass):
    """Stokes drag + buoyancy-corrected gravity from rest: v(t) = v_t (1 - exp(-t/tau))."""
    sc = still_gas(**{'forces.virtual_mass': virtual_mass, 'max_step': 1e-3})
    rho_p, rho_f, mu = 1000.0, 1.2, sc.viscosity
    sim = Simulation(sc)
    z0 = 19.0
    sim.add_particles([[0.0, 0.0, z0]], [[0.0, 0.0, 0.0]], diameter, rho_p)
    rho_eff = rho_p + (0.5 * rho_f if virtual_mass else 0.0)
    tau = rho_eff * diameter**2 / (18 * mu)
    v_t = -(rho_p - rho_f) * G * diameter**2 / (18 * mu)
    t_end = 0.05
    events = sim.advance(t_end)
    assert len(events) == 0
    z, vz = sim.particles.state[2, 0], sim.particles.state[5, 0]
    decay = math.exp(-t_end / tau)
    assert vz == pytest.approx(v_t * (1 - decay), rel=1e-10)
    assert z == pytest.approx(z0 + v_t * t_end - v_t * tau * (1 - decay), abs=1e-12)
    assert sim.particles.state[0, 0] == 0.0 and sim.particles.state[3, 0] == 0.0


def test_schiller_naumann_terminal_velocity():
    """A 500 um particle settles at v solving (rho_p - rho_f) V_p g = 3 pi mu D f(Re) v."""
    sc = still_gas(**{'forces.drag_law': 'schiller_naumann', 'max_step': 2e-3})
    d, rho_p, rho_f, mu = 500e-6, 2000.0, 1.2, sc.viscosity
    stokes_v = (rho_p - rho_f) * G * d**2 / (18 * mu)

    def balance(v):
        re = rho_f * d * v / mu
        return v * (1 + 0.15 * re**0.687) - stokes_v

    v_terminal = brentq(balance, 1e-6, stokes_v)
    sim = Simulation(sc)
    sim.add_particles([[0.0, 0.0, 19.5]], [[0.0, 0.0, 0.0]], d, rho_p)
    sim.advance(6.0)  # ~20 relaxation times at the terminal f
    assert sim.particles.n == 1
    assert -sim.particles.state[5, 0] == pytest.approx(v_terminal, rel=1e-8)
    assert stokes_v / v_terminal > 3  # the correction matters at this Reynolds number


def test_settling_particle_hits_headwall_at_the_right_time():
    """The headwall event of a settling particle is at z = 0, at the analytic time."""
    sc = still_gas(**{'forces.virtual_mass': False, 'max_step': 1e-2})
    d, rho_p, mu = 50e-6, 1000.0, sc.viscosity
    sim = Simulation(sc)
    z0 = 0.05
    sim.add_particles([[0.0, 0.0, z0]], [[0.0, 0.0, 0.0]], d, rho_p)
    tau = rho_p * d**2 / (18 * mu)
    v_t = (rho_p - 1.2) * G * d**2 / (18 * mu)
    events = sim.advance(10.0)
    assert len(events) == 1
    (ev,) = events.to_dicts()
    assert ev['type'] == 'headwall'
    assert abs(ev['z']) < 1e-12
    t_hit = brentq(lambda t: z0 - v_t * t + v_t * tau * (1 - math.exp(-t / tau)), 0, 100)
    assert ev['t'] == pytest.approx(t_hit, rel=1e-9)


def test_small_particle_follows_srm_streamline():
    """A 1 um particle (St ~ 1e-6) conserves the SRM stream function psi = z F = -z r u_r."""
    sc = scenario({'chamber': 'srm', 'forces.gravity': False})
    sim = Simulation(sc)
    a = sc.radius
    start = np.array([[0.95 * a, 0.0, 0.5 * a]])
    sim.add_particles(start, None, 1e-6, sc.particle_density(500.0))

    def psi(points):
        u = sim.gas_velocity(points)
        r = np.hypot(points[:, 0], points[:, 1])
        u_r = (u[:, 0] * points[:, 0] + u[:, 1] * points[:, 1]) / r
        return -(points[:, 2] / a) * (r / a) * u_r / sc.velocity_scale

    psi0 = psi(start)[0]
    checked = 0
    for _ in range(100):
        events = sim.advance(0.005)
        if sim.particles.n == 0:
            break
        checked += 1
        pos = sim.particles.positions
        assert psi(pos)[0] == pytest.approx(psi0, rel=1e-4)
        slip = sim.particles.velocities - sim.gas_velocity(pos)
        assert np.linalg.norm(slip) < 1e-3 * np.linalg.norm(sim.gas_velocity(pos))
    assert checked > 5
    (ev,) = events.to_dicts()
    assert ev['type'] == 'exit'  # carried to the nozzle end along its streamline
    assert ev['z_over_a'] * ev['r_over_a'] ** 2 == pytest.approx(
        psi0 * 2 / math.pi, rel=0.05)  # psi ~ z sin(theta) ~ z pi r^2 / 2 near the axis


def test_a_particle_on_the_srm_axis_follows_the_linear_axial_flow_exactly():
    """On the SRM axis the gas moves as u = (0, 0, Z z) with Z constant, so a Stokes particle
    there (no other force) obeys the linear z'' = lambda (Z z - z'): z(t) = A e^(s1 t) + B
    e^(s2 t), s^2 + lambda s - lambda Z = 0. The tracer (Cartesian form on the axis, the strain
    Z frozen into its (z, w_z) block) follows it within 1e-7 a while e^(s1 t) grows 100-fold
    (measured 1.9e-8 a), and exits at the analytic time, in 18 steps (301 with the growth in
    the explicit remainder)."""
    sc = scenario({'chamber': 'srm', 'forces.drag_law': 'stokes', 'forces.gravity': False,
                   'forces.virtual_mass': False, 'forces.pressure_gradient': False,
                   'forces.saffman': False, 'forces.faxen': False})
    sim = Simulation(sc)
    a, d, rho_p = sc.radius, 5e-6, sc.particle_density(200.0)
    z0 = 0.05 * a
    gas = sim.gas_velocity(np.array([[0.0, 0.0, z0], [0.0, 0.0, 2.0 * z0]]))
    assert np.all(gas[:, :2] == 0.0)
    strain = gas[0, 2] / z0
    assert gas[1, 2] == pytest.approx(2.0 * strain * z0, rel=1e-12)
    lam = 18.0 * sc.viscosity / (rho_p * d**2)
    root = math.sqrt(lam * lam + 4.0 * lam * strain)
    s1, s2 = 0.5 * (-lam + root), 0.5 * (-lam - root)
    big = (strain * z0 - s2 * z0) / (s1 - s2)  # z(0) = z0, z'(0) = Z z0: moving with the gas
    sim.add_particles([[0.0, 0.0, z0]], None, d, rho_p)

    def exact(t):
        return big * math.exp(s1 * t) + (z0 - big) * math.exp(s2 * t)

    t_exit = brentq(lambda t: exact(t) - sc.length, 0.0, 100.0 / s1)
    assert exact(t_exit) / z0 > 50.0
    worst = 0.0
    while sim.t < 0.9 * t_exit:
        sim.advance(0.02 * t_exit)
        x, y, z = sim.particles.state[:3, 0]
        assert x == 0.0 and y == 0.0
        worst = max(worst, abs(z - exact(sim.t)) / a)
    assert worst < 1e-7
    events = sim.advance(t_exit)
    (ev,) = events.to_dicts()
    assert ev['type'] == 'exit'
    assert ev['t'] == pytest.approx(t_exit, rel=1e-7)
    assert ev['steps'] <= 30, ev['steps']


def test_tracer_in_bv_moves_with_the_gas_inner_vortex():
    """A 1 um particle at r = 0.5 in the BV swirls with u_theta > 0 and moves towards the exit."""
    sc = scenario({'chamber': 'bv'})
    sim = Simulation(sc)
    a = sc.radius
    sim.add_particles([[0.5 * a, 0.0, 0.5 * a]], None, 1e-6, sc.particle_density(100.0))
    sim.advance(1e-3)
    x, y, z, vx, vy, _ = sim.particles.state[:, 0]
    assert x * vy - y * vx > 0  # counter-clockwise about +z like u_theta
    assert z > 0.5 * a

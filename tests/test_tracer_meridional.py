"""The meridional-plane tracer against the Cartesian form (docs/TRACER.md, SPEC §3).

The Cartesian form is the oracle: the flow and the forces in the local basis (e_r, e_theta, e_z)
are the Cartesian ones turned, to round-off, at random points of both chambers; the tracer's
meridional and turning-frame equations are the Cartesian equations of motion rewritten; and
trajectories near or through the axis, across the switching radius, and under gravity along x
agree with scipy Radau on the Cartesian equations (`engine.reference`), with no particle left
`invalid`. Last, the step budget: every BV reference particle reaches its fate in <= 1 000 steps.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import REPO

from particle_sim.engine import stepper
from particle_sim.engine.reference import reference_trajectory
from particle_sim.engine.simulation import Simulation
from particle_sim.physics.forces import (
    GX,
    GZ,
    drag_rate,
    drag_slope,
    other_acceleration,
    particle_coefficients,
)
from particle_sim.physics.parameters import scenario
from particle_sim.physics.params_file import read_params_file

FORCES = ('faxen', 'virtual_mass', 'pressure_gradient', 'saffman', 'gravity')
TILTED = [5.0, -3.0, -7.5]  # m/s^2, with components across the axis


def make_sim(kind: str, gravity=TILTED, only: str | None = None, **over) -> Simulation:
    """The built-in BV or SRM scenario (the BV gas derived from V: rho_f = 4.8e-3 kg/m^3) with
    Schiller–Naumann drag; `only` leaves just that force beside drag."""
    params = {'chamber': kind, 'forces.drag_law': 'schiller_naumann', 'gravity': list(gravity)}
    if only is not None:
        params.update({f'forces.{f}': f == only for f in FORCES})
    params.update(over)
    return Simulation(scenario(params))


def turn(theta: float) -> np.ndarray:
    """The matrix whose rows are e_r, e_theta, e_z at angle theta: local = R @ Cartesian."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def split(sample) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    smp = np.asarray(sample)
    return smp[0:3], smp[3:12].reshape(3, 3), smp[12:15]


def random_points(sim: Simulation, n: int, seed: int):
    """(r, theta, z) in m, rad, m: r up to 1.05 a (a little past the wall), some near the
    axis."""
    rng = np.random.default_rng(seed)
    a, length = sim.scenario.radius, sim.scenario.length
    r = a * np.concatenate([rng.uniform(0.0, 1.05, n - 4), [1e-7, 1e-4, 2e-3, 0.999]])
    return r, rng.uniform(-math.pi, math.pi, n), rng.uniform(0.0, length, n)


@pytest.mark.parametrize('kind', ['bv', 'srm'])
def test_the_flow_in_the_local_basis_is_the_cartesian_flow_turned(kind):
    """u, grad u and the vector Laplacian of `meridional_sample` at (r, z) are the Cartesian
    ones at (r cos theta, r sin theta, z) in the basis (e_r, e_theta, e_z), to round-off, and
    carry the frame terms: G_r_theta = -u_theta / r, G_theta_theta = u_r / r."""
    sim = make_sim(kind)
    g = sim._g
    for r, theta, z in zip(*random_points(sim, 60, seed=3), strict=True):
        local = split(stepper.flow_sample(sim._kind, sim._prm, sim._tab, g, stepper.MERIDIONAL,
                                          r, 0.0, z))
        cart = split(stepper.flow_sample(sim._kind, sim._prm, sim._tab, g, stepper.CARTESIAN,
                                         r * math.cos(theta), r * math.sin(theta), z))
        rot = turn(theta)
        for mine, theirs in zip(local, (rot @ cart[0], rot @ cart[1] @ rot.T, rot @ cart[2]),
                                strict=True):
            scale = max(np.abs(theirs).max(), 1e-300)
            np.testing.assert_allclose(mine, theirs, rtol=0, atol=1e-12 * scale)
        (ur, ut, _), grad, _ = local
        assert grad[0, 1] == pytest.approx(-ut / r, rel=1e-9, abs=1e-9 * abs(grad).max())
        assert grad[1, 1] == pytest.approx(ur / r, rel=1e-9, abs=1e-9 * abs(grad).max())


@pytest.mark.parametrize('kind', ['bv', 'srm'])
@pytest.mark.parametrize('force', FORCES)
def test_each_force_in_the_local_basis_is_the_cartesian_force_turned(kind, force):
    """Faxen, virtual mass, pressure gradient, Saffman and (tilted) gravity, each alone, from
    the local sample, slip and gravity equal the Cartesian acceleration turned into (e_r,
    e_theta, e_z), to round-off, at random points and slips; and the force is not zero there
    (the comparison could fail)."""
    sim = make_sim(kind, only=force)
    c, g = sim._c, sim._g
    rng = np.random.default_rng(11)
    vs = sim.scenario.velocity_scale
    coef = particle_coefficients(30e-6, 40.0, c)
    largest = 0.0
    for r, theta, z in zip(*random_points(sim, 40, seed=5), strict=True):
        rot = turn(theta)
        cart_smp = stepper.flow_sample(sim._kind, sim._prm, sim._tab, g, stepper.CARTESIAN,
                                       r * math.cos(theta), r * math.sin(theta), z)
        local_smp = stepper.flow_sample(sim._kind, sim._prm, sim._tab, g, stepper.MERIDIONAL,
                                        r, 0.0, z)
        w = rng.normal(0.0, 0.2 * vs, 3)
        gvec = c[GX:GZ + 1]
        cart = np.array(other_acceleration(coef, c, cart_smp, *w, *gvec))
        local = np.array(other_acceleration(coef, c, local_smp, *(rot @ w), *(rot @ gvec)))
        scale = max(np.abs(cart).max(), 1e-300)
        np.testing.assert_allclose(local, rot @ cart, rtol=0, atol=1e-11 * scale)
        largest = max(largest, np.abs(cart).max())
    assert largest > 0.0


def cartesian_rates(sim, coef, x, v):
    """(x', v') of the Cartesian equations (thesis ch. 2) at the chamber-frame state, SI."""
    c = sim._c
    smp = stepper.flow_sample(sim._kind, sim._prm, sim._tab, sim._g, stepper.CARTESIAN, *x)
    u, grad, _ = split(smp)
    w = u - v
    lam = drag_rate(coef, c, *w)
    acc = lam * w + np.array(other_acceleration(coef, c, smp, *w, *c[GX:GZ + 1]))
    return v, acc, grad @ v - acc  # x', v', w' = (u(x))' - v'


@pytest.mark.parametrize('kind', ['bv', 'srm'])
def test_the_tracer_equations_are_the_cartesian_equations_rewritten(kind):
    """At random states, the meridional form's (r', theta' = psi' / r_n, z', w_local') and the
    turning frame's (x', w') (frame rate Omega, at a time tau into the step) equal the
    Cartesian (x', v') rewritten: r' = v_r, theta' = v_theta / r, w_local' = R w_cart' +
    theta' (w_theta, -w_r, 0); in a frame turned by phi + Omega tau: x' = R v - Omega e_z x x,
    w' = R w_cart' + Omega (w_y, -w_x, 0). Each with a strain S frozen into the (z, w_z) block
    (its N_z = u_z - S z: z' = S z - w_z + N_z), the meridional one with a shear C coupling r
    into psi (psi' = C (r - r_n) - w_theta + N_psi) and r_n off r (psi' = r_n theta')."""
    sim = make_sim(kind)
    c = sim._c
    rng = np.random.default_rng(7)
    vs = sim.scenario.velocity_scale
    coef = particle_coefficients(20e-6, 40.0, c)
    for r, theta, z in zip(*random_points(sim, 30, seed=9), strict=True):
        x = np.array([r * math.cos(theta), r * math.sin(theta), z])
        u = sim.gas_velocity(x[None])[0]
        v = u + rng.normal(0.0, 0.1 * vs, 3)
        xdot, _, wdot = cartesian_rates(sim, coef, x, v)
        rot = turn(theta)
        w_cart = u - v
        # meridional: state (r, 0, z, w_local), frame (theta, r_n near r)
        w = rot @ w_cart
        smp = stepper.flow_sample(sim._kind, sim._prm, sim._tab, sim._g, stepper.MERIDIONAL,
                                  r, 0.0, z)
        rate = drag_rate(coef, c, *w)
        lam = drag_slope(coef, rate)
        p = (r, 0.0, z, *w)
        strain = rng.uniform(0.0, 2.0) * vs / sim.scenario.radius
        shear = rng.normal(0.0, 10.0) * vs / sim.scenario.radius
        r_n = r * (1.0 + rng.uniform(-0.05, 0.05))
        n = np.array(stepper._derivative(
            smp, coef, c, lam, rate, p, (stepper.MERIDIONAL, theta, r_n, 0.0, strain, shear),
            0.0))
        vel = rot @ xdot
        thetadot = vel[1] / r
        mine = np.concatenate([n[:3] - w + [0.0, shear * (r - r_n), strain * z],
                               n[3:] - lam * w])
        expected = np.concatenate([[vel[0], r_n * thetadot, vel[2]],
                                   rot @ wdot + thetadot * np.array([w[1], -w[0], 0.0])])
        scale = np.abs(expected).max()
        np.testing.assert_allclose(mine, expected, rtol=0, atol=1e-10 * scale)
        # turning frame: the frame at phi + omega tau, the state (R x, R w_cart)
        phi, omega, tau = rng.uniform(-3, 3), rng.normal(0.0, vs / sim.scenario.radius), 1e-4
        rot = turn(phi + omega * tau)
        xf, wf = rot @ x, rot @ w_cart
        smp = stepper.flow_sample(sim._kind, sim._prm, sim._tab, sim._g, stepper.CARTESIAN,
                                  *xf)
        n = np.array(stepper._derivative(smp, coef, c, lam, rate, (*xf, *wf),
                                         (stepper.CARTESIAN, phi, 0.0, omega, strain, 0.0),
                                         tau))
        mine = np.concatenate([n[:3] - wf + [0.0, 0.0, strain * z], n[3:] - lam * wf])
        expected = np.concatenate([rot @ xdot - omega * np.array([-xf[1], xf[0], 0.0]),
                                   rot @ wdot + omega * np.array([wf[1], -wf[0], 0.0])])
        scale = np.abs(expected).max()
        np.testing.assert_allclose(mine, expected, rtol=0, atol=1e-10 * scale)


def traced(sim: Simulation, x0, v0, diameter, density, times, end=10.0):
    """The engine's positions (k, 3) m at `times` before the fate, and the fate event (None if
    the particle is still live at `end`, s)."""
    sim.add_particles(np.asarray(x0, float)[None], np.asarray(v0, float)[None], diameter,
                      density)
    positions = []
    for t in (*times, end):
        while sim.particles.n and sim.t < t * (1 - 1e-12):
            events = sim.advance(min(0.01, t - sim.t))
            if len(events):
                (fate,) = events.to_dicts()
                return np.array(positions).reshape(-1, 3), fate
        if sim.particles.n and t < end:
            positions.append(sim.particles.state[:3, 0].copy())
    return np.array(positions).reshape(-1, 3), None


def gap_to_radau(sim, x0, v0, diameter, density, times, end=10.0, axis_ratio=None,
                 form='cartesian'):
    """Largest distance / a of the engine's trajectory from scipy Radau's (rtol 1e-11, the
    Cartesian or the cylindrical equations) at `times` and at the fate (or at `end`, s), the
    fate event (None: live at `end`) and the Radau solution."""
    if axis_ratio is not None:
        sim._g[stepper.AXIS_RADIUS] = axis_ratio * sim.scenario.radius
    radau = reference_trajectory(sim, x0, v0, diameter, density, end, times=times,
                                 rtol=1e-11, form=form)
    pos, fate = traced(sim, x0, v0, diameter, density, times, end)
    k = min(len(pos), len(radau.t))
    gaps = np.linalg.norm(pos[:k] - radau.state[:k, :3], axis=1).tolist()
    if fate is None:
        assert radau.fate == 'alive'
    else:
        assert fate['type'] == radau.fate
        gaps.append(np.linalg.norm(radau.state_fate[:3] - [fate[c] for c in 'xyz']))
        assert fate['t'] == pytest.approx(radau.t_fate, rel=1e-6)
    return max(gaps) / sim.scenario.radius, fate, radau


AXIS_CASES = {
    # an SRM particle carried towards the axis (no swirl): from r/a = 0.003 to below 1e-3 a
    'srm_towards_the_axis': ('srm', (0.003, 0.0, 0.2), None, 10e-6, 500.0),
    # injected on the axis, with the gas velocity (both chambers)
    'bv_on_the_axis': ('bv', (0.0, 0.0, 0.5), None, 25e-6, 100.0),
    'srm_on_the_axis': ('srm', (0.0, 0.0, 1.0), None, 100e-6, 500.0),
    # a click at r = 0 (the node's default particle); tilted gravity takes it off the axis
    'bv_click_at_r_0': ('bv', (0.0, 0.0, 0.1), None, 25e-6, 100.0),
    # no swirl to keep it off the axis: thrown through the axis of the SRM
    'srm_through_the_axis': ('srm', (0.05, 0.0, 2.0), (-3.0, 0.0, 0.0), 100e-6, 500.0),
    # a heavy BV particle thrown across the core, whose swirl the drag has not yet given it
    'bv_across_the_core': ('bv', (0.005, 0.0, 1.0), (-40.0, 0.0, 0.0), 50e-6, 1e4),
}


@pytest.mark.slow
@pytest.mark.parametrize('case', sorted(AXIS_CASES))
def test_near_and_through_the_axis_no_particle_is_invalid_and_radau_agrees(case):
    """Every way near r = 0 (carried there, injected or clicked there, thrown through it): the
    fate is Radau's (none invalid; SRM to the fate, BV over its first 10 ms, where the Cartesian
    Radau stays affordable), located within 1e-5 a, the trajectory within 1e-5 a at the sample
    times, at the default tolerance; and the particle did come within the switching radius (a
    Cartesian-form stretch)."""
    kind, (r, theta, z), velocity, diameter, ratio = AXIS_CASES[case]
    sim = make_sim(kind)
    a = sim.scenario.radius
    x0 = np.array([r * a * math.cos(theta), r * a * math.sin(theta), z * a])
    v0 = sim.gas_velocity(x0[None])[0] if velocity is None else np.array(velocity)
    end = 10.0 if kind == 'srm' else 0.01
    times = np.linspace(0.002, 0.3, 8) if kind == 'srm' else np.linspace(0.0005, 0.01, 8)
    gap, fate, radau = gap_to_radau(sim, x0, v0, diameter,
                                    sim.scenario.particle_density(ratio), times, end)
    dense = reference_trajectory(sim, x0, v0, diameter, sim.scenario.particle_density(ratio),
                                 end, times=np.linspace(0.0, min(end, radau.t_fate), 20001),
                                 rtol=1e-11)
    assert np.hypot(dense.state[:, 0], dense.state[:, 1]).min() < stepper.AXIS_RADIUS_RATIO * a
    assert fate is None or fate['type'] != 'invalid'
    assert gap < 1e-5, gap


@pytest.mark.slow
def test_a_trajectory_across_the_switching_radius_is_as_accurate_as_one_that_stays_out():
    """The SRM particle carried towards the axis crosses r = 1e-3 a: traced with the switch
    (meridional, then Cartesian) its error against Radau is within 2x that of the same
    particle traced in the meridional form throughout (switching radius 0) and in the Cartesian
    form throughout (switching radius beyond the wall), all at the default tolerance."""
    kind, (r, _, z), _, diameter, ratio = AXIS_CASES['srm_towards_the_axis']
    errors = {}
    for name, axis in (('switch', None), ('meridional', 0.0), ('cartesian', 10.0)):
        sim = make_sim(kind)
        a = sim.scenario.radius
        x0 = np.array([r * a, 0.0, z * a])
        errors[name] = gap_to_radau(sim, x0, sim.gas_velocity(x0[None])[0], diameter,
                                    sim.scenario.particle_density(ratio),
                                    np.linspace(0.01, 0.3, 10), axis_ratio=axis)[0]
    assert errors['switch'] < 1e-5
    assert errors['switch'] <= 2 * max(errors['meridional'], errors['cartesian'], 1e-9), errors


@pytest.mark.slow
@pytest.mark.parametrize(('kind', 'diameter', 'ratio', 'r'), [
    ('bv', 25e-6, 1000.0, 0.5), ('srm', 100e-6, 500.0, 0.5)])
def test_gravity_along_x_agrees_with_the_cartesian_form(kind, diameter, ratio, r):
    """Gravity along +x (its local components turn with theta): at the default tolerance the
    trajectory and fate agree within 1e-5 a with Radau (cylindrical equations) and with the
    tracer's Cartesian form throughout at tolerance 1e-11, and differ from the same particle
    under the thesis's -g e_z by far more (the test could fail)."""
    fates = {}
    for name, gravity in (('x', [9.81, 0.0, 0.0]), ('z', [0.0, 0.0, -9.81])):
        sim = make_sim(kind, gravity=gravity)
        a = sim.scenario.radius
        x0 = np.array([0.0, r * a, 0.01 * a])
        v0 = sim.gas_velocity(x0[None])[0]
        density = sim.scenario.particle_density(ratio)
        times = np.linspace(0.002, 0.1 if kind == 'srm' else 0.01, 6)
        gap, fate, _ = gap_to_radau(sim, x0, v0, diameter, density, times,
                                    form='meridional')
        assert gap < 1e-5, gap
        fates[name] = np.array([fate[c] for c in 'xyz'])
        cartesian = make_sim(kind, gravity=gravity, tolerance=1e-11)
        cartesian._g[stepper.AXIS_RADIUS] = 10.0 * a  # the Cartesian form throughout
        _, oracle = traced(cartesian, x0, v0, diameter, density, times)
        assert oracle['type'] == fate['type']
        assert np.linalg.norm(fates[name] - [oracle[c] for c in 'xyz']) < 1e-5 * a
    assert np.linalg.norm(fates['x'] - fates['z']) > 1e-3 * a


def bv_reference_fate(diameter: float, r: float, forces: str) -> dict:
    params = read_params_file(REPO / 'msg_configs' / 'bv_thesis.yaml')
    params.update({'forces.drag_law': 'schiller_naumann',
                   **{f'forces.{f}': forces == 'all' for f in FORCES}})
    sim = Simulation(scenario(params))
    a = sim.scenario.radius
    x0 = np.array([r * a, 0.0, 0.001 * a])
    sim.add_particles(x0[None], None, diameter, sim.scenario.particle_density(100.0))
    while sim.particles.n:
        events = sim.advance(0.01)
    (fate,) = events.to_dicts()
    return fate


@pytest.mark.parametrize('forces', ['drag', 'all'])
@pytest.mark.parametrize('r', [0.1, 0.9])
@pytest.mark.parametrize('diameter', [1e-6, 5e-6, 25e-6, 50e-6])
def test_every_bv_reference_particle_reaches_its_fate_within_1000_steps(diameter, r, forces):
    """The BV reference cases of docs/TRACER.md (msg_configs/bv_thesis.yaml: SRM gas, wall at
    r/a = 0.99; Schiller–Naumann) at the file's tolerance, from r/a = 0.1 and 0.9, z/a =
    0.001: the fate event's `steps` <= 1 000 (the Cartesian tracer took up to 28 000)."""
    fate = bv_reference_fate(diameter, r, forces)
    assert fate['type'] in ('exit', 'wall_impact', 'headwall')
    assert 0 < fate['steps'] <= 1000, fate['steps']


def test_the_particles_rising_in_the_inner_vortex_spend_no_steps_on_the_axial_growth():
    """The 1 um BV reference particle from r/a = 0.1 rises in the inner vortex, where the gas's
    axial velocity grows as u_z = z Z(r): with the strain Z(r_n) frozen into the (z, w_z) block
    the growth is integrated exactly, and it exits within 300 steps (meridional Radau at rtol
    1e-8: 287; 480 with the growth in the explicit remainder, where z's error estimate set the
    step; 112 with the swirl's shear frozen too, next test)."""
    fate = bv_reference_fate(1e-6, 0.1, 'drag')
    assert fate['type'] == 'exit'
    assert fate['steps'] <= 300, fate['steps']


@pytest.mark.parametrize('r', [0.1, 0.9])
def test_the_young_particles_spend_no_steps_on_the_swirls_shear(r):
    """The 5 um BV reference particle starts at the headwall, where the swirl's shear r_n
    d(u_theta / r)/dr is up to ~1.5e4 1/s: with it frozen into the linear part as psi's coupling
    to r, psi's estimate no longer sets the step, and it exits within 350 steps from either
    start (271 and 297; with the shear in the explicit remainder 533 and 632)."""
    fate = bv_reference_fate(5e-6, r, 'drag')
    assert fate['type'] == 'exit'
    assert fate['steps'] <= 350, fate['steps']

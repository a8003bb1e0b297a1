"""Solid-rocket-motor Reynolds numbers and force magnitudes, thesis Figs 4-1..4-4 (§4.1).

Table 3-1 reference with all forces on and gravity -9.81 e_z (towards the headwall). The thesis
"injects at the headwall"; here the particle starts at (r/a, z/a) = (0.5, 0.5) with the gas
velocity (at z/a = 0.1 near the wall a 100 um particle at U_w = 0.1 m/s falls back onto the
headwall). Forces are scaled by rho_f U_w^2 D^2 (thesis §4.1). The gas is fixed (rho_f = 0.3
kg/m^3, nu = 1e-4 m^2/s): changing U_w changes eps = 1 / Re_inj.
"""

from __future__ import annotations

import numpy as np

from ..engine.simulation import Simulation
from .common import (
    SRM_GAS_NU,
    figure,
    force_histories,
    forces_along,
    plot_force_history,
    save,
    srm_reference,
    start_points,
    track,
    um,
)

R0, Z0 = 0.5, 0.5
DT_OUT, T_END = 0.02, 20.0  # flow times a / U_w
D_REF = 100e-6
RE_INJ = tuple(float(x) for x in np.geomspace(10.0, 100.0, 11))  # thesis Fig 4-4 range


def _reynolds_panel(ax, hists, labels, columns, panel):
    for hist, label in zip(hists, labels, strict=True):
        ax.plot(hist['z'], np.where(hist['re_r'] > 1e-8, hist['re_r'], np.nan),  # t = 0: no slip
                label=label)
        n = len(hist['z'])
        columns.setdefault('panel', []).extend([panel] * n)
        columns.setdefault('case', []).extend([label] * n)
        columns.setdefault('z_over_a', []).extend(hist['z'].tolist())
        columns.setdefault('re_r', []).extend(hist['re_r'].tolist())
    ax.set(xlabel='axial distance z/a', ylabel='relative Reynolds number Re_r', yscale='log')
    ax.legend(fontsize=7)


def fig4_1(out, deltas=(100.0, 500.0, 1000.0),
           diameters=(10e-6, 50e-6, 100e-6, 200e-6, 500e-6)) -> dict:
    """Fig 4-1: Re_r along z, (a) 100 um for several density ratios, (b) sizes at delta = 500."""
    sc = srm_reference(1.0)
    by_delta = force_histories(sc, R0, Z0, [(D_REF, d) for d in deltas], DT_OUT, T_END)
    by_size = force_histories(sc, R0, Z0, [(d, 500.0) for d in diameters], DT_OUT, T_END)
    fig, (ax_a, ax_b) = figure(2)
    columns: dict = {}
    _reynolds_panel(ax_a, by_delta, [f'delta = {d:g}' for d in deltas], columns, 'a')
    _reynolds_panel(ax_b, by_size, [um(d) for d in diameters], columns, 'b')
    ax_a.set_title('(a) D = 100 um')
    ax_b.set_title('(b) delta = 500')
    fig.suptitle('Fig. 4-1: SRM relative Reynolds number, U_w = 1 m/s, all forces, start '
                 f'r/a = {R0}, z/a = {Z0}, gas rho_f = 0.3 kg/m^3', fontsize=9)
    save(fig, out, 'fig4_1', columns)
    return {'max_re_r_by_delta': {d: float(h['re_r'].max()) for d, h in zip(deltas, by_delta,
                                                                           strict=True)},
            'max_re_r_by_size_um': {d * 1e6: float(h['re_r'].max())
                                    for d, h in zip(diameters, by_size, strict=True)}}


def _force_figure(out, name: str, wall_velocities) -> dict:
    fig, axes = figure(len(wall_velocities))
    columns: dict = {}
    summary = {}
    for ax, uw in zip(axes, wall_velocities, strict=True):
        sc = srm_reference(uw)
        hist = force_histories(sc, R0, Z0, [(D_REF, 500.0)], DT_OUT, T_END)[0]
        scale = sc.gas_density * uw**2 * D_REF**2
        plot_force_history(ax, hist, scale, columns, f'U_w = {uw:g} m/s')
        ax.set_title(f'U_w = {uw:g} m/s (eps = {sc["srm.epsilon"]:g}), {hist["fate"]}')
        summary[uw] = {k: float(np.median(np.linalg.norm(hist[k], axis=1)))
                       for k in ('drag', 'gravity', 'pressure_gradient', 'virtual_mass',
                                 'saffman', 'faxen')}
    fig.suptitle(f'Fig. {name[3:].replace("_", "-")}: forces on a 100 um particle in the SRM, '
                 f'delta = 500,\nstart r/a = {R0}, z/a = {Z0}, all forces, gas rho_f = 0.3 kg/m^3',
                 fontsize=9)
    save(fig, out, name, columns)
    return {'median_force_N': summary}


def fig4_2(out) -> dict:
    """Fig 4-2: force magnitudes along z, 100 um, U_w = 10 m/s."""
    return _force_figure(out, 'fig4_2', (10.0,))


def fig4_3(out) -> dict:
    """Fig 4-3: force magnitudes along z, 100 um, U_w = 1 and 0.1 m/s."""
    return _force_figure(out, 'fig4_3', (1.0, 0.1))


def forces_at_station(re_inj: float, z_over_a: float = 10.0, r_over_a: float = R0,
                      relax: float = 10.0, **overrides) -> dict[str, float]:
    """Force magnitudes (N) on a 100 um, delta = 500 particle placed at (r/a, z/a) with the gas
    velocity and left to relax for `relax` response times (its local quasi-steady slip), at
    U_w = Re_inj nu / a (thesis Fig 4-4, Re_inj = a U_w / nu)."""
    sc = srm_reference(re_inj * SRM_GAS_NU / 0.1, **overrides)
    sim = Simulation(sc)
    rho = sc.particle_density(500.0)
    sim.add_particles(start_points(sc, np.array([r_over_a]), z_over_a), None, D_REF, rho)
    tau = sc.response_time(D_REF, rho)
    tracks = track(sim, relax * tau, relax * tau)
    state = tracks.states[0][-1:]
    f = forces_along(sim, state, D_REF, rho)
    return {k: float(np.linalg.norm(f[k])) for k in ('drag', 'gravity', 'pressure_gradient',
                                                      'virtual_mass', 'saffman', 'faxen')}


def crossover(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    """x where a - b changes sign (log-linear interpolation), nan if it does not."""
    d = np.log(a) - np.log(b)
    k = np.flatnonzero(np.sign(d[:-1]) != np.sign(d[1:]))
    if not len(k):
        return float('nan')
    i = k[0]
    t = d[i] / (d[i] - d[i + 1])
    return float(np.exp(np.log(x[i]) + t * (np.log(x[i + 1]) - np.log(x[i]))))


def fig4_4(out, re_inj=RE_INJ) -> dict:
    """Fig 4-4: forces at z/a = 10 against Re_inj = 10..100, with the drag/gravity crossover.

    Two drags: the full drag (gravity on: it carries the particle's weight, so it can never
    fall below it) and the drag of the flow lag alone (gravity off) — the one that crosses."""
    re_inj = np.asarray(re_inj, float)
    full = [forces_at_station(r) for r in re_inj]
    lag = [forces_at_station(r, **{'forces.gravity': False}) for r in re_inj]
    columns = {'re_inj': re_inj, 'wall_velocity_m_s': re_inj * SRM_GAS_NU / 0.1}
    for name in ('drag', 'gravity', 'pressure_gradient', 'virtual_mass', 'saffman', 'faxen'):
        columns[f'{name}_N'] = np.array([f[name] for f in full])
    columns['drag_flow_lag_N'] = np.array([f['drag'] for f in lag])
    cross = crossover(re_inj, columns['drag_flow_lag_N'], columns['gravity_N'])
    cross_full = crossover(re_inj, columns['drag_N'], columns['gravity_N'])
    fig, (ax,) = figure(1, width=6.0)
    for name, label in (('drag_N', 'drag (all forces)'), ('drag_flow_lag_N',
                                                          'drag, gravity off (flow lag)'),
                        ('gravity_N', 'gravity'), ('pressure_gradient_N', 'surface'),
                        ('virtual_mass_N', 'virtual mass'), ('saffman_N', 'Saffman lift'),
                        ('faxen_N', 'Faxen')):
        ax.plot(re_inj, columns[name], marker='o', ms=3, label=label)
    if np.isfinite(cross):
        ax.axvline(cross, color='k', ls=':', label=f'crossover Re_inj = {cross:.1f}')
    ax.axvline(17.7, color='grey', ls='--', lw=0.8, label='thesis crossover 17.7')
    ax.set(xscale='log', yscale='log', xlabel='injection Reynolds number Re_inj = a U_w / nu',
           ylabel='|F| (N)',
           title='Fig. 4-4: SRM forces at z/a = 10, r/a = 0.5, 100 um, delta = 500\n'
           '(gas fixed: nu = 1e-4 m^2/s, rho_f = 0.3 kg/m^3; U_w = Re_inj nu / a)')
    ax.title.set_fontsize(9)
    ax.legend(fontsize=7, loc='center left', bbox_to_anchor=(1.02, 0.5))
    save(fig, out, 'fig4_4', columns)
    return {'crossover_flow_lag_drag': cross, 'crossover_full_drag': cross_full,
            'drag_over_gravity_at_10': columns['drag_N'][0] / columns['gravity_N'][0]}

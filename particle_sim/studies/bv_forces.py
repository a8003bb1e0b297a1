"""Bidirectional-vortex force magnitudes, Reynolds numbers and apparent accelerations, thesis
Figs 5-1..5-3 (§5.1).

A particle starts at (r/a, z/a) = (0.1, 0.001) with the gas velocity, all forces on, gravity
-9.81 e_z; both gas readings (`common.BV_READINGS`). Forces are scaled by rho_f U^2 D^2 of the
reading. Fig 5-3: the cylindrical apparent accelerations r thetadot^2 (centrifugal) and
2 rdot thetadot (Coriolis, thesis Table 2-2) against gravity, m/s^2.
"""

from __future__ import annotations

import numpy as np

from .common import (
    READING_LABEL,
    bv_reference,
    figure,
    force_histories,
    plot_force_history,
    save,
    um,
)

R0, Z0 = 0.1, 0.001
DT_OUT, T_END = 0.05, 200.0  # flow times a / U
D_REF = 25e-6


def _histories(reading: str, particles):
    return force_histories(bv_reference(reading), R0, Z0, particles, DT_OUT, T_END)


def fig5_1(out) -> dict:
    """Fig 5-1: force magnitudes along z on a 25 um, delta = 100 particle, both readings."""
    fig, axes = figure(2)
    columns: dict = {}
    summary = {}
    for ax, reading in zip(axes, ('B', 'A'), strict=True):
        sc = bv_reference(reading)
        hist = _histories(reading, [(D_REF, 100.0)])[0]
        plot_force_history(ax, hist, sc.gas_density * sc.velocity_scale**2 * D_REF**2,
                           columns, f'reading {reading}')
        ax.set(xscale='log', title=f'{READING_LABEL[reading]}\n({hist["fate"]})')
        summary[reading] = {k: float(np.median(np.linalg.norm(hist[k], axis=1)))
                            for k in ('drag', 'gravity', 'pressure_gradient', 'virtual_mass',
                                      'saffman', 'faxen')}
    fig.suptitle('Fig. 5-1: forces on a 25 um particle in the BV, delta = 100, start r/a = 0.1, '
                 'z/a = 0.001', fontsize=9)
    save(fig, out, 'fig5_1', columns)
    return {'median_force_N': summary}


def fig5_2(out, diameters=(10e-6, 25e-6, 50e-6), deltas=(10.0, 100.0, 500.0)) -> dict:
    """Fig 5-2: Re_r along z, (a) sizes at delta = 100, (b) 25 um at several density ratios."""
    fig, (ax_a, ax_b) = figure(2)
    columns: dict = {k: [] for k in ('reading', 'panel', 'case', 'z_over_a', 're_r')}
    summary = {}
    for reading, ls in (('B', '-'), ('A', '--')):
        for ax, panel, cases in ((ax_a, 'a', [(d, 100.0) for d in diameters]),
                                 (ax_b, 'b', [(D_REF, d) for d in deltas])):
            for k, (hist, (d, delta)) in enumerate(zip(_histories(reading, cases), cases,
                                                       strict=True)):
                label = um(d) if panel == 'a' else f'delta = {delta:g}'
                re_r = np.where(hist['re_r'] > 1e-8, hist['re_r'], np.nan)  # t = 0: no slip
                ax.plot(hist['z'], re_r, ls, color=f'C{k}', label=f'{label}, {reading}')
                n = len(hist['z'])
                for key, val in (('reading', [reading] * n), ('panel', [panel] * n),
                                 ('case', [label] * n), ('z_over_a', hist['z']),
                                 ('re_r', hist['re_r'])):
                    columns[key] += list(val)
                summary[f'{reading},{panel},{label}'] = float(np.median(hist['re_r']))
    for ax, title in ((ax_a, '(a) delta = 100'), (ax_b, '(b) D = 25 um')):
        ax.set(xscale='log', yscale='log', xlabel='axial distance z/a',
               ylabel='relative Reynolds number Re_r', title=title)
        ax.axhline(1.0, color='grey', lw=0.6, ls=':')
        ax.legend(fontsize=6)
    fig.suptitle('Fig. 5-2: BV relative Reynolds number, start r/a = 0.1, z/a = 0.001, all forces'
                 f'\nsolid: {READING_LABEL["B"]}; dashed: {READING_LABEL["A"]}', fontsize=9)
    save(fig, out, 'fig5_2', columns)
    return {'median_re_r': summary}


def apparent_accelerations(states: np.ndarray) -> dict[str, np.ndarray]:
    """Centrifugal r thetadot^2 and Coriolis 2 rdot thetadot (m/s^2) from (k, 6) SI states."""
    x, y, vx, vy = states[:, 0], states[:, 1], states[:, 3], states[:, 4]
    r = np.hypot(x, y)
    v_r = (x * vx + y * vy) / r
    v_theta = (x * vy - y * vx) / r
    return {'centrifugal': v_theta**2 / r, 'coriolis': np.abs(2.0 * v_r * v_theta / r)}


def fig5_3(out) -> dict:
    """Fig 5-3: centrifugal, Coriolis and gravitational accelerations along z, 25 um."""
    fig, axes = figure(2)
    columns: dict = {k: [] for k in ('reading', 'z_over_a', 'centrifugal_m_s2', 'coriolis_m_s2',
                                     'gravity_m_s2')}
    summary = {}
    for ax, reading in zip(axes, ('B', 'A'), strict=True):
        hist = _histories(reading, [(D_REF, 100.0)])[0]
        acc = apparent_accelerations(hist['states'])
        z = hist['z']
        ax.plot(z, acc['centrifugal'], label='centrifugal r thetadot^2')
        ax.plot(z, acc['coriolis'], label='Coriolis |2 rdot thetadot|')
        ax.plot(z, np.full_like(z, 9.81), label='gravity g')
        ax.set(xscale='log', yscale='log', xlabel='axial distance z/a',
               ylabel='acceleration (m/s^2)', title=READING_LABEL[reading])
        ax.legend(fontsize=7)
        n = len(z)
        for key, val in (('reading', [reading] * n), ('z_over_a', z),
                         ('centrifugal_m_s2', acc['centrifugal']),
                         ('coriolis_m_s2', acc['coriolis']), ('gravity_m_s2', [9.81] * n)):
            columns[key] += list(val)
        summary[reading] = {k: float(np.median(v)) for k, v in acc.items()}
    fig.suptitle('Fig. 5-3: apparent accelerations of a 25 um particle, delta = 100, '
                 'start r/a = 0.1, z/a = 0.001', fontsize=9)
    save(fig, out, 'fig5_3', columns)
    return {'median_acceleration_m_s2': summary}

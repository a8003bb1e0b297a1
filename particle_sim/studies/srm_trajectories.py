"""Solid-rocket-motor trajectories and exit-plane radial distribution, thesis Figs 4-5..4-7.

Particles enter at the burning surface: r/a = 0.99 (inside the wall for every size up to
500 um), with the local gas velocity, drag + gravity only (thesis §4.1.2). Part (a): paths from
z/a = 0.1; part (b): the radius r/a where particles injected at z0/a = 0.1..15 cross z/a = 20
(the radial distribution at the exit). Gravity -9.81 e_z (thesis default); `srm_checks` repeats
(a) with transverse gravity (-9.81 e_x) and without gravity.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .common import figure, forces_only, save, srm_reference, stack_columns, um, write_csv
from .sweeps import run_sweep, select

DIAMETERS = (10e-6, 50e-6, 100e-6, 200e-6, 500e-6)
INJECTION_Z = (0.1, 0.5, 1.0, 2.0, 5.0, 10.0, 15.0)
R_INJECT = 0.99
DT_OUT, T_END = 0.02, 20.0  # flow times a / U_w
GRAVITY = {'axial': (0.0, 0.0, -9.81), 'transverse': (-9.81, 0.0, 0.0), 'off': None}


def _builder(wall_velocity: float = 1.0, **overrides):
    return srm_reference(wall_velocity, **overrides)


def srm_run(wall_velocity: float, z0: float, diameters=DIAMETERS, density_ratios=(500.0,),
            gravity: str = 'axial'):
    """(rows, Tracks) of particles injected at (r/a, z/a) = (0.99, z0), drag + gravity."""
    g = GRAVITY[gravity]
    ov = forces_only('drag', 'gravity') if g else forces_only('drag')
    if g:
        ov['gravity'] = g
    key = (_builder, (('wall_velocity', wall_velocity), *sorted(ov.items())))
    return run_sweep(key, (R_INJECT,), z0, tuple(diameters), tuple(density_ratios), (None,),
                     DT_OUT, T_END)


def exit_radii(wall_velocity: float, diameters=DIAMETERS, density_ratio: float = 500.0,
               injection_z=INJECTION_Z, gravity: str = 'axial') -> list[dict]:
    """One row per (z0, D): fate and r/a at the end (at z/a = 20 for 'exit')."""
    rows = []
    for z0 in injection_z:
        for row in srm_run(wall_velocity, z0, diameters, (density_ratio,), gravity)[0]:
            rows.append({'wall_velocity_m_s': wall_velocity, 'z0_over_a': z0,
                         'gravity': gravity, **row})
    return rows


def _trajectory_figure(out, name: str, cases: list[tuple[float, float]], title: str,
                       diameters=DIAMETERS, injection_z=INJECTION_Z) -> dict:
    """(a) paths from z/a = 0.1 and (b) exit radius against injection station, per case
    (U_w m/s, delta); solid/dashed lines tell the cases apart."""
    fig, (ax_a, ax_b) = figure(2, width=5.6)
    columns = {k: [] for k in ('wall_velocity_m_s', 'density_ratio', 'diameter_um', 't_s',
                               'r_over_a', 'z_over_a', 'fate')}
    dist_rows, summary = [], {}
    for k, (uw, delta) in enumerate(cases):
        ls = ('-', '--')[k]
        rows, tracks = srm_run(uw, 0.1, diameters, (delta,))
        for j, row in enumerate(sorted(rows, key=lambda r: r['diameter_um'])):
            i = row['id']
            r, z = tracks.r(i), tracks.z(i)
            ax_a.plot(z, r, ls, color=f'C{j}',
                      label=f'{row["diameter_um"]:g} um, delta {delta:g} ({row["fate"]})')
            n = len(r)
            for key, val in (('wall_velocity_m_s', [uw] * n), ('density_ratio', [delta] * n),
                             ('diameter_um', [row['diameter_um']] * n),
                             ('t_s', tracks.times[i]), ('r_over_a', r), ('z_over_a', z),
                             ('fate', [row['fate']] * n)):
                columns[key] += list(val)
            summary[f'U_w={uw:g},delta={delta:g},{row["diameter_um"]:g}um'] = (
                row['fate'], round(row['final_r_over_a'], 3), round(row['final_z_over_a'], 2))
        dist = exit_radii(uw, diameters, delta, injection_z)
        dist_rows += dist
        for j, d in enumerate(diameters):
            sub = [row for row in select(dist, diameter_um=d * 1e6) if row['fate'] == 'exit']
            sub.sort(key=lambda row: row['z0_over_a'])
            ax_b.plot([row['z0_over_a'] for row in sub],
                      [row['final_r_over_a'] for row in sub], ls, marker='o', ms=3,
                      color=f'C{j}', label=f'{um(d)}, delta {delta:g}')
    ax_a.set_xscale('symlog', linthresh=0.1, linscale=0.5)  # linear up to z/a = 0.1
    ax_a.set(xlabel='axial distance z/a (linear below 0.1, log above)',
             ylabel='radial distance r/a', ylim=(0, 1.02), xlim=(0, 20.0),
             title='(a) trajectories from z/a = 0.1, r/a = 0.99')
    ax_b.set(xlabel='injection station z0/a (at r/a = 0.99)',
             ylabel='r/a where the particle crosses z/a = 20', xscale='log', ylim=(0, 1.02),
             title='(b) radial distribution at z/a = 20 (exits only)')
    ax_a.legend(fontsize=6)
    ax_b.legend(fontsize=6)
    fig.suptitle(title, fontsize=9)
    save(fig, out, name, columns)
    write_csv(Path(out) / f'{name}_distribution.csv', stack_columns(dist_rows))
    return summary


def fig4_5(out, diameters=DIAMETERS, injection_z=INJECTION_Z) -> dict:
    """Fig 4-5: SRM trajectories and exit distribution, U_w = 1 m/s, delta = 500."""
    return _trajectory_figure(out, 'fig4_5', [(1.0, 500.0)],
                              'Fig. 4-5: SRM, U_w = 1 m/s, delta = 500, drag + gravity '
                              '(-9.81 e_z)', diameters, injection_z)


def fig4_6(out, diameters=DIAMETERS, injection_z=INJECTION_Z) -> dict:
    """Fig 4-6: the same at U_w = 0.01 m/s."""
    return _trajectory_figure(out, 'fig4_6', [(0.01, 500.0)],
                              'Fig. 4-6: SRM, U_w = 0.01 m/s, delta = 500, drag + gravity '
                              '(-9.81 e_z)', diameters, injection_z)


def fig4_7(out, diameters=DIAMETERS, injection_z=INJECTION_Z) -> dict:
    """Fig 4-7: U_w = 0.01 m/s, density ratios 100 (solid) and 1000 (dashed)."""
    return _trajectory_figure(out, 'fig4_7', [(0.01, 100.0), (0.01, 1000.0)],
                              'Fig. 4-7: SRM, U_w = 0.01 m/s, delta = 100 (solid) and 1000 '
                              '(dashed), drag + gravity (-9.81 e_z)', diameters, injection_z)


def srm_checks(out, diameters=DIAMETERS) -> dict:
    """Exit radius (or fate) of particles from z/a = 0.1 against D for gravity axial,
    transverse and off, at U_w = 1 and 0.01 m/s, delta = 500."""
    fig, axes = figure(2)
    rows_all, summary = [], {}
    for ax, uw in zip(axes, (1.0, 0.01), strict=True):
        for gravity in GRAVITY:
            rows = exit_radii(uw, diameters, 500.0, (0.1,), gravity)
            rows.sort(key=lambda row: row['diameter_um'])
            rows_all += rows
            d = [row['diameter_um'] for row in rows]
            r = [row['final_r_over_a'] if row['fate'] == 'exit' else np.nan for row in rows]
            k = list(GRAVITY).index(gravity)
            ax.plot(d, r, ('-', '--', ':')[k], marker='osD'[k], ms=(8, 6, 4)[k], color=f'C{k}',
                    label=f'gravity {gravity}: exit')
            other = [row for row in rows if row['fate'] != 'exit']
            ax.plot([row['diameter_um'] for row in other],
                    [row['final_r_over_a'] for row in other], 'osD'[k], ms=(8, 6, 4)[k],
                    mfc='none', color=f'C{k}', ls='none',
                    label=f'gravity {gravity}: wall/headwall' if other else None)
            summary[f'U_w={uw:g},gravity={gravity}'] = [
                (row['diameter_um'], row['fate'], round(row['final_r_over_a'], 3))
                for row in rows]
        ax.set(xscale='log', xlabel='particle diameter D (um)',
               ylabel='r/a at z/a = 20 (filled), at impact (open)', ylim=(0, 1.05),
               title=f'U_w = {uw:g} m/s, delta = 500, from r/a = 0.99, z/a = 0.1')
        ax.legend(fontsize=7)
    fig.suptitle('SRM check: exit radius against size for the direction of gravity (axial -9.81 '
                 'e_z, transverse -9.81 e_x, off), drag + gravity, gas rho_f = 0.3 kg/m^3',
                 fontsize=9)
    save(fig, out, 'srm_checks', stack_columns(rows_all))
    return summary

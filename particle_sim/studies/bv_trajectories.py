"""Bidirectional-vortex trajectories and their extent, thesis Figs 5-4..5-9 (§5.2-5.5).

Particles start at z/a = 0.001 with the local gas velocity (Fig 5-9: with velocity (0, 0, v0))
and feel drag only (Schiller-Naumann), as the thesis does after Fig 5-1. Both gas readings are
run (`common.BV_READINGS`); a particle "reaches the wall" at r/a = 0.99: the sweeps run with
`wall_radius_ratio = 0.99` (`common.WALL_REACHED`) and the engine's wall_impact event, located
inside the step, ends the particle there. (The no-slip layer of eq. 3.27 removes the swirl at
r = 1, so heavy particles creep towards the wall without touching r = a.) Diameters are
diameters (the thesis alternates "radii").
"""

from __future__ import annotations

import math

import numpy as np

from .common import (
    READING_LABEL,
    WALL_REACHED,
    bv_reference,
    figure,
    forces_only,
    save,
    stack_columns,
)
from .sweeps import critical_diameters, run_sweep, select, threshold_diameter

DIAMETERS = tuple(float(d) * 1e-6 for d in np.r_[1, np.arange(2, 51, 2)])
START_RADII = (0.1, 0.5, 0.9)
Z0 = 0.001  # z/a of injection, thesis §5.2
DT_OUT, T_END = 0.1, 200.0  # flow times a / U (2 ms)
STYLE = {'B': '-', 'A': '--'}


def bv_run(reading: str, r0=START_RADII, diameters=DIAMETERS, density_ratios=(100.0,),
           axial_velocities=(None,), kappa: float = 0.05, forces=('drag',), **overrides):
    """(rows, Tracks) of `sweeps.run_sweep` for the BV reference case of `reading`; drag only
    unless `forces` says otherwise; `overrides`: further parameters by dotted name."""
    ov = _overrides(kappa, forces, **overrides)
    key = (_builder, (('reading', reading), *sorted(ov.items())))
    rows, tracks = run_sweep(key, tuple(r0), Z0, tuple(diameters), tuple(density_ratios),
                             tuple(axial_velocities), DT_OUT, T_END)
    return [{'reading': reading, 'kappa': kappa, **row} for row in rows], tracks


def bv_sweep(reading: str, **kw) -> list[dict]:
    """The rows of `bv_run`."""
    return bv_run(reading, **kw)[0]


def _builder(reading: str = 'B', **overrides):
    return bv_reference(reading, **overrides)


def _overrides(kappa: float = 0.05, forces=('drag',), **overrides) -> dict:
    return {**forces_only(*forces), 'bv.kappa': kappa, 'wall_radius_ratio': WALL_REACHED,
            **overrides}


def _critical(groups: list[tuple[str, list[dict]]], readings) -> dict[tuple[str, str], float]:
    """critical_diameters (um, to 0.1 um) of each (group label, reading), drag only; the rows
    of a group share kappa, start radius, density ratio and start velocity."""
    out = {}
    for reading in readings:
        by_kappa: dict[float, list[tuple[str, list[dict]]]] = {}
        for label, rows in groups:
            sub = [row for row in rows if row['reading'] == reading]
            by_kappa.setdefault(sub[0]['kappa'], []).append((label, sub))
        for kappa, members in by_kappa.items():
            sc = _builder(reading, **_overrides(kappa))
            values = critical_diameters(sc, [rows for _, rows in members], Z0, T_END)
            out.update({(label, reading): v for (label, _), v in zip(members, values,
                                                                      strict=True)})
    return out


def _max_distance_figure(out, name: str, title: str, groups: list[tuple[str, list[dict]]],
                         readings=('B', 'A'), critical: bool = False) -> dict:
    """Two panels, max r/a and max z/a against diameter, one line per (group, reading); with
    `critical`, the bisected critical diameters (drag only) beside the grid thresholds."""
    fig, (ax_r, ax_z) = figure(2)
    rows_all = []
    for k, (label, rows) in enumerate(groups):
        for reading in readings:
            sub = [row for row in rows if row['reading'] == reading]
            d = [row['diameter_um'] for row in sub]
            colour = f'C{k}'
            style = dict(color=colour, marker='os^vDxP+*<>h'[k % 12], ms=3.5,
                         mfc='none' if reading == 'A' else colour)
            ax_r.plot(d, [row['max_r_over_a'] for row in sub], STYLE[reading],
                      label=f'{label}, {reading}', **style)
            ax_z.plot(d, [row['max_z_over_a'] for row in sub], STYLE[reading],
                      label=f'{label}, {reading}', **style)
            rows_all += [{'group': label, **row} for row in sub]
    ax_r.axhline(WALL_REACHED, color='grey', lw=0.8, ls=':',
                 label=f'wall event r/a = {WALL_REACHED:g}')
    ax_r.set(xlabel='particle diameter D (um)', ylabel='maximum radial distance r/a',
             title='(a) maximum radial distance', ylim=(0, 1.02))
    ax_z.set(xlabel='particle diameter D (um)', ylabel='maximum axial distance z/a',
             title='(b) maximum axial distance', yscale='log')
    handles, labels = ax_r.get_legend_handles_labels()
    ax_z.legend(handles, labels, fontsize=7, loc='center left', bbox_to_anchor=(1.02, 0.5))
    gas = '; '.join(f'{("solid", "dashed")[k]}: {READING_LABEL[r]}'
                    for k, r in enumerate(readings)) if len(readings) > 1 else \
        READING_LABEL[readings[0]]
    fig.suptitle(f'{title}\n{gas}', fontsize=9)
    summary = {f'threshold_um[{label},{reading}]': threshold_diameter(
        [row for row in rows if row['reading'] == reading])
        for label, rows in groups for reading in readings}
    if critical:
        found = {key: v for key, v in _critical(groups, readings).items() if not math.isnan(v)}
        summary.update({f'critical_um[{label},{reading}]': v
                        for (label, reading), v in found.items()})
        ax_r.text(0.02, 0.02, 'critical D (bisection to 0.1 um):\n' + '\n'.join(
            f'{label}, {reading}: {v:.1f} um' for (label, reading), v in found.items()),
            transform=ax_r.transAxes, fontsize=6, va='bottom')
    save(fig, out, name, stack_columns(rows_all))
    return summary


def fig5_4(out, diameters=(1e-6, 25e-6, 50e-6)) -> dict:
    """Fig 5-4: trajectories r/a(z/a) of 1, 25, 50 um from r/a = 0.1, 0.5, 0.9 (drag only)."""
    fig, axes = figure(len(diameters), 2, width=4.2, height=3.6)
    columns = {k: [] for k in ('reading', 'id', 'diameter_um', 'r0_over_a', 't_s',
                               'r_over_a', 'z_over_a', 'fate')}
    summary = {}
    for row_k, reading in enumerate(('B', 'A')):
        rows, tracks = bv_run(reading, diameters=tuple(diameters))
        for col, d in enumerate(diameters):
            ax = axes[row_k * len(diameters) + col]
            for row in select(rows, diameter_um=d * 1e6):
                i = row['id']
                r, z = tracks.r(i), tracks.z(i)
                ax.plot(z, r, label=f'r0 = {row["r0_over_a"]} ({row["fate"]})')
                n = len(r)
                for key, val in (('reading', [reading] * n), ('id', [i] * n),
                                 ('diameter_um', [d * 1e6] * n),
                                 ('r0_over_a', [row['r0_over_a']] * n),
                                 ('t_s', tracks.times[i]), ('r_over_a', r), ('z_over_a', z),
                                 ('fate', [row['fate']] * n)):
                    columns[key] += list(val)
                summary[f'{reading},{d * 1e6:g}um,r0={row["r0_over_a"]}'] = (
                    row['fate'], round(row['max_r_over_a'], 3), round(row['max_z_over_a'], 4),
                    row['z_at_wall_over_a'])
            ax.set(xscale='log', xlim=(1e-4, 5.0), ylim=(0, 1.02), xlabel='axial distance z/a',
                   ylabel='radial distance r/a',
                   title=f'{d * 1e6:g} um, reading {reading}')
            ax.axvline(Z0, color='grey', lw=0.6, ls='--')
            ax.axhline(1 / math.sqrt(2), color='grey', lw=0.6, ls=':')
            ax.legend(fontsize=6)
    fig.suptitle('Fig. 5-4: BV trajectories, delta = 100, kappa = 0.05, drag only, start z/a = '
                 '0.001 (dashed) with the gas velocity; dotted: mantle r/a = 0.707; wall event at '
                 f'r/a = {WALL_REACHED:g}\ntop: {READING_LABEL["B"]}; bottom: '
                 f'{READING_LABEL["A"]}', fontsize=9)
    save(fig, out, 'fig5_4', columns)
    return summary


def fig5_5(out, diameters=DIAMETERS) -> dict:
    """Fig 5-5: maximum r/a and z/a against diameter for start radii 0.1, 0.5, 0.9."""
    groups = [(f'r0 = {r0}', bv_sweep('B', r0=(r0,), diameters=diameters)
               + bv_sweep('A', r0=(r0,), diameters=diameters)) for r0 in START_RADII]
    summary = _max_distance_figure(
        out, 'fig5_5', 'Fig. 5-5: BV maximum distances, delta = 100, kappa = 0.05, drag only',
        groups, critical=True)
    big = round(max(diameters) * 1e6, 6)
    for reading in ('B', 'A'):
        row = select(bv_sweep(reading, r0=(0.1,), diameters=diameters), diameter_um=big)[0]
        summary[f'z_at_wall_{big:g}um_r0=0.1[{reading}]'] = row['z_at_wall_over_a']
        small = select(bv_sweep(reading, r0=(0.1,), diameters=diameters),
                       diameter_um=round(min(diameters) * 1e6, 6))[0]
        summary[f'fate_{min(diameters) * 1e6:g}um_r0=0.1[{reading}]'] = small['fate']
    return summary


def _kappa_figure(out, name: str, r0: float, diameters) -> dict:
    groups = [(f'kappa = {k}', bv_sweep('B', r0=(r0,), diameters=diameters, kappa=k)
               + bv_sweep('A', r0=(r0,), diameters=diameters, kappa=k))
              for k in (0.01, 0.05, 0.1)]
    return _max_distance_figure(
        out, name, f'Fig. {name[3:].replace("_", "-")}: BV maximum distances against kappa, '
        f'start r/a = {r0}, delta = 100, drag only', groups, critical=True)


def fig5_6(out, diameters=DIAMETERS) -> dict:
    """Fig 5-6: maximum distances for kappa = 0.01, 0.05, 0.1, start r/a = 0.1."""
    return _kappa_figure(out, 'fig5_6', 0.1, diameters)


def fig5_7(out, diameters=DIAMETERS) -> dict:
    """Fig 5-7: maximum distances for kappa = 0.01, 0.05, 0.1, start r/a = 0.9."""
    return _kappa_figure(out, 'fig5_7', 0.9, diameters)


def fig5_8(out, diameters=DIAMETERS) -> dict:
    """Fig 5-8: maximum distances for density ratios 10, 100, 500, start r/a = 0.1."""
    groups = []
    for delta in (10.0, 100.0, 500.0):
        rows = [row for reading in ('B', 'A') for row in bv_sweep(
            reading, r0=(0.1,), diameters=diameters, density_ratios=(10.0, 100.0, 500.0))
            if row['density_ratio'] == delta]
        groups.append((f'delta = {delta:g}', rows))
    return _max_distance_figure(
        out, 'fig5_8', 'Fig. 5-8: BV maximum distances against density ratio, start r/a = 0.1, '
        'kappa = 0.05, drag only', groups, critical=True)


def fig5_9(out, diameters=DIAMETERS) -> dict:
    """Fig 5-9: maximum distances for initial axial velocities 1, 10, 100 m/s (r/a = 0.1, 0.9)."""
    groups = []
    for r0 in (0.1, 0.9):
        for v0 in (1.0, 10.0, 100.0):
            rows = [row for reading in ('B', 'A') for row in bv_sweep(
                reading, r0=(0.1, 0.9), diameters=diameters, axial_velocities=(1.0, 10.0, 100.0))
                if row['v0_m_s'] == v0 and row['r0_over_a'] == r0]
            groups.append((f'r0 = {r0}, v0 = {v0:g} m/s', rows))
    return _max_distance_figure(
        out, 'fig5_9', 'Fig. 5-9: BV maximum distances against initial axial velocity v0 '
        '(start at rest but for v0 e_z), kappa = 0.05, delta = 100, drag only', groups)


VARIANTS = {
    'drag only (reference)': {},
    'all forces': {'forces': ('drag', 'faxen', 'virtual_mass', 'pressure_gradient', 'saffman',
                              'gravity')},
    'all forces, transverse gravity': {
        'forces': ('drag', 'faxen', 'virtual_mass', 'pressure_gradient', 'saffman', 'gravity'),
        'gravity': (-9.81, 0.0, 0.0)},
    'Stokes drag': {'forces_drag_law': 'stokes'},
    'start at rest': {'axial_velocities': (0.0,)},
}


def bv_checks(out, diameters=DIAMETERS) -> dict:
    """Robustness of Figs 5-5/5-6: the wall-reaching diameter at r/a = 0.1 and 0.9 for the forces
    switched on, the gravity direction, the drag law and the start velocity (reading B)."""
    groups = []
    for label, var in VARIANTS.items():
        kw = dict(var)
        if 'gravity' in kw:
            kw['gravity'] = list(kw['gravity'])
        if 'forces_drag_law' in kw:
            kw['forces.drag_law'] = kw.pop('forces_drag_law')
        rows = bv_sweep('B', r0=(0.1, 0.9), diameters=diameters, **_hashable(kw))
        groups.append((label, [row for row in rows if row['r0_over_a'] == 0.1]))
    summary = _max_distance_figure(
        out, 'bv_checks', 'BV checks (start r/a = 0.1): forces, gravity direction, drag law, '
        'start velocity; kappa = 0.05, delta = 100', groups, readings=('B',))
    return summary


def _hashable(kw: dict) -> dict:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in kw.items()}

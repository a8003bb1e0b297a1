"""Mean-flow velocity profiles: thesis Fig. 3-3 (BV, eqs. 3.26-3.28) and the SRM profiles of
§3.1 (Taylor-Culick, eps = 0, and the viscous Majdalani-Akiki solution, eqs. 3.11-3.12).

Nondimensional (velocities by U or U_w, lengths by a), sampled on the x axis, so u_x = u_r and
u_y = u_theta. BV at z/a = 0.1 (thesis §3.2.5); SRM u_z at z/a = 10.
"""

from __future__ import annotations

import numpy as np

from ..flows.bidirectional_vortex import BidirectionalVortex
from ..flows.solid_rocket_motor import SolidRocketMotor
from .common import figure, save

R = np.linspace(0.0, 1.0, 201)


def _on_axis(flow, z: float) -> np.ndarray:
    pts = np.stack([R, np.zeros_like(R), np.full_like(R, z)], axis=1)
    return flow.velocity(pts)


def fig3_3(out, kappa: float = 0.05, vortex_reynolds: float = 250.0, z: float = 0.1) -> dict:
    """Fig 3-3: BV axial, azimuthal and radial velocity against r/a (Table 3-2 reference)."""
    u = _on_axis(BidirectionalVortex(kappa, vortex_reynolds), z)
    fig, axes = figure(3, width=4.0)
    for ax, (k, name) in zip(axes, ((2, 'axial u_z'), (1, 'azimuthal u_theta'),
                                    (0, 'radial u_r')), strict=True):
        ax.plot(R, u[:, k])
        ax.axhline(0.0, color='grey', lw=0.6)
        ax.set(xlabel='radial distance r/a', ylabel=f'{name} / U', title=f'{name}, z/a = {z:g}')
    fig.suptitle(f'Fig. 3-3: bidirectional vortex, kappa = {kappa:g}, V = {vortex_reynolds:g} '
                 '(Table 3-2: U = 50 m/s, a = 0.1 m; velocities over U, the same for both gas '
                 'readings)', fontsize=9)
    save(fig, out, 'fig3_3', {'r_over_a': R, 'u_r': u[:, 0], 'u_theta': u[:, 1],
                              'u_z': u[:, 2], 'z_over_a': np.full_like(R, z)})
    sign = np.sign(u[1:-5, 2])
    mantle = R[1:-5][np.flatnonzero(sign[:-1] != sign[1:])[0] + 1]
    return {'mantle_r_over_a': float(mantle),
            'u_theta_peak_r_over_a': float(R[np.argmax(u[:, 1])])}


def srm_profiles(out, z: float = 10.0, epsilons=(0.0, 0.001, 0.01)) -> dict:
    """SRM u_r and u_z against r/a: Taylor-Culick (eps = 0) and viscous eps = 0.001, 0.01."""
    fig, (ax_r, ax_z) = figure(2)
    columns: dict = {'r_over_a': R}
    for k, eps in enumerate(epsilons):
        flow = SolidRocketMotor(eps, 'taylor_culick' if eps == 0 else 'viscous')
        u = _on_axis(flow, z)
        label = 'Taylor-Culick' if eps == 0 else f'viscous, eps = {eps:g}'
        style = {'ls': ('-', '--', ':')[k % 3], 'lw': (3.0, 1.8, 1.8)[k % 3]}
        ax_r.plot(R, u[:, 0], label=label, **style)
        ax_z.plot(R, u[:, 2], label=label, **style)
        columns[f'u_r[eps={eps:g}]'] = u[:, 0]
        columns[f'u_z[eps={eps:g}]'] = u[:, 2]
    ax_r.set(xlabel='radial distance r/a', ylabel='u_r / U_w', title='radial velocity')
    ax_z.set(xlabel='radial distance r/a', ylabel='u_z / U_w',
             title=f'axial velocity, z/a = {z:g}')
    ax_r.legend(fontsize=7)
    ax_z.legend(fontsize=7)
    fig.suptitle('SRM mean flow (thesis §3.1, eqs. 3.11-3.12), a = 0.1 m, velocities over the '
                 'wall injection velocity U_w; the three curves differ by < 1 %', fontsize=9)
    save(fig, out, 'srm_profiles', columns)
    return {'u_z_axis_over_z': {eps: float(columns[f'u_z[eps={eps:g}]'][0] / z)
                                for eps in epsilons}}

"""`study hot-spots`: where particles land on the walls, and how hard (SPEC §3, Walls).

The thesis asks of Figs. 5-4..5-9 which particles reach the wall; the hot-spot maps
(engine.hot_spots) say where they land and with what: deposited mass and impact energy per
wall area, on the side wall (z, theta) and the headwall (r, theta), for the two reference
scenarios as their files stand (`msg_configs/bv_reference.yaml`, every force, SRM gas, stick
walls at r = a; `msg_configs/srm_reference.yaml`):

- BV: a 1-100 um log-uniform spread released over the headwall (r/a 0.1..0.9, all around,
  z/a = 0.001, with the gas velocity), as the thesis releases its particles;
- SRM: a 100-1000 um log-uniform spread released over the head end (r/a 0.05..0.95, z/a
  0.01..1.01), where the axial gas is slow and gravity (-9.81 m/s^2 along e_z) brings the
  heaviest onto the headwall (further down the chamber every particle exits: the injecting
  side wall keeps them off it).

Each case runs until every particle has ended or `T_END` flow times have passed.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from matplotlib.colors import LogNorm

from ..engine.hot_spots import MAP_COLUMNS, HotSpotMap, WallMap
from ..engine.request import parse_request
from ..engine.simulation import Simulation
from ..physics.parameters import scenario
from ..physics.params_file import read_params_file, scenario_file
from .common import figure, save

T_END = 250.0  # flow times a/U (BV: 0.5 s) or a/U_w (SRM: 25 s)
COUNT = 200
CASES = {
    'bv_reference': ('bv_reference.yaml', {
        'count': COUNT, 'position': {'r': 0.5, 'theta': 0.0, 'z': 0.001},
        'spread': {'r': 0.8, 'theta': 6.283, 'z': 0.0},
        'diameter': {'min': 1.0e-6, 'max': 100.0e-6, 'distribution': 'log-uniform'},
        'velocity': 'fluid', 'label': 'hot-spots'}),
    'srm_reference': ('srm_reference.yaml', {
        'count': COUNT, 'position': {'r': 0.5, 'theta': 0.0, 'z': 0.51},
        'spread': {'r': 0.9, 'theta': 6.283, 'z': 1.0},
        'diameter': {'min': 100.0e-6, 'max': 1000.0e-6, 'distribution': 'log-uniform'},
        'velocity': 'fluid', 'label': 'hot-spots'}),
}
QUANTITY_LABELS = {'mass': 'deposited mass (kg/m^2)', 'energy': 'impact energy (J/m^2)'}


def case_map(name: str) -> tuple[HotSpotMap, dict[str, int], float]:
    """Run case `name` of CASES: its hot-spot map, the event counts and the radius a (m)."""
    file, request = CASES[name]
    sim = Simulation(scenario(read_params_file(scenario_file(file))))
    sim.inject(parse_request(json.dumps(request), sim.request_defaults()))
    counts: dict[str, int] = {}
    for batch in sim.run(T_END * sim.scenario.flow_time(), 0.05 * T_END *
                         sim.scenario.flow_time(), until_done=True):
        for kind, k in batch.counts().items():
            counts[kind] = counts.get(kind, 0) + k
    counts['still_live'] = sim.particles.n
    return sim.hot_spots, counts, sim.scenario.radius


def _panel(fig, ax, wall: WallMap, quantity: str, radius: float, title: str) -> None:
    values = np.ma.masked_less_equal(wall.per_area(quantity), 0.0)
    theta = wall.theta_edges
    if wall.coordinate == 'z':
        ax.set(xlabel='theta (rad)', ylabel='z/a', title=title)
        x, y, image = theta, wall.edges / radius, values
        x, y = np.asarray(x), np.asarray(y)
    else:
        ax.set(xlabel='x/a', ylabel='y/a', title=title, aspect='equal')
        t, r = np.meshgrid(theta, wall.edges / radius)
        x, y, image = r * np.cos(t), r * np.sin(t), values
    ax.set(xlim=(x.min(), x.max()), ylim=(y.min(), y.max()))
    if values.count() == 0:
        ax.text(0.5, 0.5, 'no contact', transform=ax.transAxes, ha='center')
        return
    mesh = ax.pcolormesh(x, y, image, norm=LogNorm(values.min(), values.max()),
                         cmap='inferno', shading='flat')
    fig.colorbar(mesh, ax=ax, label=QUANTITY_LABELS[quantity])


def hot_spots(out: Path | str) -> dict:
    """hot-spots.png (per case: side-wall and headwall maps of deposited mass and impact
    energy per area) and hot-spots.csv (every bin: the case, then engine.hot_spots
    MAP_COLUMNS)."""
    fig, axes = figure(ncols=4, nrows=len(CASES), width=4.2, height=3.8)
    columns: dict[str, list] = {name: [] for name in ('case', *MAP_COLUMNS)}
    summary = {}
    for row, name in enumerate(CASES):
        hs, counts, radius = case_map(name)
        for col, (wall, quantity) in enumerate((w, q) for w in hs.walls
                                                for q in ('mass', 'energy')):
            _panel(fig, axes[4 * row + col], wall, quantity, radius,
                   f'{name}: {wall.wall}, {quantity}')
        for values in hs.rows():
            columns['case'].append(name)
            for key, value in zip(MAP_COLUMNS, values, strict=True):
                columns[key].append(value)
        summary[name] = {'counts': counts, 'deposited_mass_kg': hs.total('mass'),
                         'impact_energy_J': hs.total('energy'),
                         'impacts': int(hs.total('impacts'))}
    save(fig, Path(out), 'hot-spots', columns)
    return summary

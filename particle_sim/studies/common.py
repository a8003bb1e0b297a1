"""Shared pieces of the thesis-figure studies: reference scenarios, trajectory recording, output.

Reference cases: thesis Table 3-1 (SRM) and Table 3-2 (BV). The BV gas is ambiguous (SPEC §3):
reading 'A' derives it from the vortex Reynolds number (nu = U a / Re, Re = V / (2 pi kappa),
rho_f = mu / nu = 4.8e-3 kg/m^3), reading 'B' takes the SRM gas (rho_f = 0.3 kg/m^3). The SRM
gas is held fixed at the Table 3-1 reference (nu = eps a U_w = 1e-4 m^2/s, rho_f = 0.3 kg/m^3)
when U_w changes, so eps = nu / (a U_w) = 1 / Re_inj follows U_w (thesis Fig. 4-4).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..engine.simulation import Simulation  # noqa: E402
from ..physics.forces import FORCE_NAMES  # noqa: E402
from ..physics.parameters import Scenario, scenario  # noqa: E402
from ..physics.params_file import read_params_file, scenario_file  # noqa: E402

SRM_GAS_NU = 1.0e-4  # m^2/s: eps a U_w at the Table 3-1 reference (0.001 * 0.1 m * 1 m/s)
SRM_GAS_DENSITY = 0.3  # kg/m^3: mu / nu = 3e-5 / 1e-4
BV_READINGS = {'A': 0.0, 'B': SRM_GAS_DENSITY}  # gas.density per reading (0.0 = derived)
READING_LABEL = {'A': 'reading A: gas from V (rho_f = 4.8e-3 kg/m^3)',
                 'B': 'reading B: SRM gas (rho_f = 0.3 kg/m^3)'}
WALL_REACHED = 0.99  # wall_radius_ratio of the BV sweeps: the engine's wall event at r = 0.99 a
# (the no-slip layer of eq. 3.27 stops heavy particles just short of r = a)
DEFAULT_OUT = Path('docs/figures')


def forces_only(*names: str) -> dict[str, bool]:
    """Force switches with only `names` on (e.g. 'drag', 'gravity')."""
    return {f'forces.{n}': n in names for n in FORCE_NAMES}


def srm_reference(wall_velocity: float = 1.0, **overrides: Any) -> Scenario:
    """Table 3-1 (`msg_configs/srm_reference.yaml`: a = 0.1 m, L/a = 20, mu = 3e-5 Pa s,
    delta = 500, D = 100 um) with the gas fixed (rho_f = 0.3 kg/m^3), so eps = nu / (a U_w)
    follows the wall velocity U_w (m/s)."""
    p = read_params_file(scenario_file('srm_reference.yaml'))
    p.update({'srm.wall_velocity': wall_velocity,
              'srm.epsilon': SRM_GAS_NU / (p['chamber_radius'] * wall_velocity),
              'gas.density': SRM_GAS_DENSITY})
    p.update(overrides)
    return scenario(p)


def bv_reference(reading: str = 'B', **overrides: Any) -> Scenario:
    """Table 3-2 (`msg_configs/bv_reference.yaml`: U = 50 m/s, a = 0.1 m, L/a = 5,
    kappa = 0.05, V = 250, delta = 100, D = 25 um) with the gas of `reading` ('A' or 'B',
    module docstring)."""
    p = read_params_file(scenario_file('bv_reference.yaml'))
    p['gas.density'] = BV_READINGS[reading]
    p.update(overrides)
    return scenario(p)


def start_points(sc: Scenario, r_over_a: np.ndarray, z_over_a: float) -> np.ndarray:
    """(k, 3) m: points at radii r/a on the x axis, at axial station z/a."""
    r = np.asarray(r_over_a, float)
    return np.stack([r * sc.radius, np.zeros_like(r), np.full_like(r, z_over_a * sc.radius)],
                    axis=1)


@dataclass
class Tracks:
    """Recorded trajectories: per particle id, the sampled states and its fate.

    `fate[i]`: 'exit', 'wall_impact' (r = wall_radius_ratio a), 'headwall' (engine events, the
    state recorded at the located event), or 'alive' (still in the chamber at the end).
    """

    radius: float
    times: dict[int, np.ndarray] = field(default_factory=dict)
    states: dict[int, np.ndarray] = field(default_factory=dict)  # (k, 6) SI
    fate: dict[int, str] = field(default_factory=dict)

    def r(self, i: int) -> np.ndarray:
        """r/a along particle i's path."""
        s = self.states[i]
        return np.hypot(s[:, 0], s[:, 1]) / self.radius

    def z(self, i: int) -> np.ndarray:
        """z/a along particle i's path."""
        return self.states[i][:, 2] / self.radius

    def final(self, i: int) -> tuple[float, float]:
        """(r/a, z/a) of the last recorded state of particle i."""
        return float(self.r(i)[-1]), float(self.z(i)[-1])

    def max_radius(self, i: int) -> float:
        return float(self.r(i).max())

    def max_axial(self, i: int) -> float:
        return float(self.z(i).max())

    def z_at_radius(self, i: int, r_over_a: float) -> float:
        """z/a where particle i first reaches r/a (nan if it never does)."""
        r = self.r(i)
        hit = np.flatnonzero(r >= r_over_a)
        return float(self.z(i)[hit[0]]) if len(hit) else math.nan


def track(sim: Simulation, dt_out: float, t_end: float, progress=None) -> Tracks:
    """Advance `sim` in steps of dt_out (s) up to t_end (s) or until no particle is left,
    recording every live particle's state after each step and at its event.

    The engine ends particles at its events (wall at r = wall_radius_ratio a, headwall, exit).
    `progress`: an optional callable taking the fraction of t_end done (for tqdm)."""
    a = sim.scenario.radius
    chunks_t, chunks_id, chunks_s = [], [], []
    fate: dict[int, str] = {}

    def record(t, ids, states):
        chunks_t.append(np.broadcast_to(t, (len(ids),)).astype(float))
        chunks_id.append(np.asarray(ids, np.int64))
        chunks_s.append(np.array(states, float))  # copy: engine arrays are reused

    ps = sim.particles
    record(sim.t, ps.ids[:ps.n], ps.state[:, :ps.n].T)
    t0 = sim.t
    while ps.n and sim.t - t0 < t_end - 1e-12:
        batch = sim.advance(min(dt_out, t_end - (sim.t - t0)))
        for ev in batch.to_dicts():
            fate[ev['id']] = ev['type']
        if len(batch):
            record(batch.t, batch.ids, batch.state)
        n = ps.n
        record(sim.t, ps.ids[:n], ps.state[:, :n].T)
        if progress is not None:
            progress((sim.t - t0) / t_end)
    for i in ps.ids[:ps.n]:
        fate[int(i)] = 'alive'
    t_all = np.concatenate(chunks_t)
    id_all = np.concatenate(chunks_id)
    s_all = np.concatenate(chunks_s)
    order = np.lexsort((t_all, id_all))
    t_all, id_all, s_all = t_all[order], id_all[order], s_all[order]
    ids, first = np.unique(id_all, return_index=True)
    out = Tracks(radius=a, fate=fate)
    for i, lo, hi in zip(ids, first, list(first[1:]) + [len(id_all)], strict=True):
        out.times[int(i)] = t_all[lo:hi]
        out.states[int(i)] = s_all[lo:hi]
    return out


def forces_along(sim: Simulation, states: np.ndarray, diameter: float, density: float
                 ) -> dict[str, np.ndarray]:
    """physics.forces.force_breakdown at the (k, 6) SI states of one particle (newtons)."""
    from ..physics.forces import force_breakdown
    u, grad, lap = sim.gas_sample(states[:, :3])
    k = len(states)
    return force_breakdown(sim.scenario, u, grad, lap, states[:, 3:], np.full(k, diameter),
                           np.full(k, density))


def write_csv(path: Path, columns: dict[str, Any]) -> None:
    """One CSV with a header; `columns` maps name -> equal-length sequence."""
    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(columns)
    rows = zip(*(np.asarray(columns[n]).tolist() for n in names), strict=True)
    with path.open('w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in rows:
            w.writerow([f'{v:.6g}' if isinstance(v, float) else v for v in row])


def stack_columns(rows: list[dict[str, Any]]) -> dict[str, list]:
    """List of row dicts (same keys) -> column dict for write_csv."""
    return {k: [row[k] for row in rows] for k in rows[0]} if rows else {}


def save(fig, out: Path, name: str, columns: dict[str, Any]) -> Path:
    """Write `name`.png (the figure, closed) and `name`.csv (the plotted data) in `out`."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    png = out / f'{name}.png'
    fig.savefig(png, dpi=110, bbox_inches='tight')  # keeps outside legends and titles
    plt.close(fig)
    write_csv(out / f'{name}.csv', columns)
    return png


def figure(ncols: int = 1, nrows: int = 1, width: float = 5.2, height: float = 4.0):
    """A matplotlib figure with a grid of axes (always a flat array)."""
    fig, axes = plt.subplots(nrows, ncols, figsize=(width * ncols, height * nrows),
                             squeeze=False)
    return fig, axes.ravel()


def um(diameter: float) -> str:
    """'25 um' from metres."""
    return f'{diameter * 1e6:g} um'


def force_histories(sc: Scenario, r0: float, z0: float, particles: list[tuple[float, float]],
                    dt_out: float, t_end: float) -> list[dict[str, np.ndarray]]:
    """Force breakdown (N) along the trajectories of particles [(D m, delta)] started together
    at (r/a, z/a) = (r0, z0) with the gas velocity; dt_out, t_end in flow times. Each history
    also holds 't' (s), 'r', 'z' (over a) and the states (k, 6) SI."""
    sim = Simulation(sc)
    k = len(particles)
    diameters = np.array([p[0] for p in particles])
    densities = np.array([sc.particle_density(p[1]) for p in particles])
    ids = sim.add_particles(start_points(sc, np.full(k, r0), z0), None, diameters, densities)
    tracks = track(sim, dt_out * sc.flow_time(), t_end * sc.flow_time())
    out = []
    for i, d, rho in zip(ids, diameters, densities, strict=True):
        i = int(i)
        hist = forces_along(sim, tracks.states[i], d, rho)
        hist.update(t=tracks.times[i], r=tracks.r(i), z=tracks.z(i), states=tracks.states[i],
                    fate=tracks.fate[i])
        out.append(hist)
    return out


FORCE_LABELS = {'drag': 'drag', 'pressure_gradient': 'surface (pressure gradient + shear)',
                'virtual_mass': 'virtual mass', 'saffman': 'Saffman lift', 'faxen': 'Faxen',
                'gravity': 'gravity'}


def plot_force_history(ax, hist: dict, scale: float, columns: dict, case: str) -> None:
    """Each force's magnitude / scale against z/a on a log axis; appends to `columns`."""
    z = hist['z']
    mags = {name: np.linalg.norm(hist[name], axis=1) / scale for name in FORCE_LABELS}
    floor = 1e-12 * max(float(m.max()) for m in mags.values())  # below: round-off (zero slip)
    for name, label in FORCE_LABELS.items():
        mag = mags[name]
        ax.plot(z, np.where(mag > floor, mag, np.nan), label=label)
        columns.setdefault('case', []).extend([case] * len(z))
        columns.setdefault('force', []).extend([name] * len(z))
        columns.setdefault('z_over_a', []).extend(z.tolist())
        columns.setdefault('r_over_a', []).extend(hist['r'].tolist())
        columns.setdefault('force_scaled', []).extend(mag.tolist())
    ax.set(yscale='log', xlabel='axial distance z/a', ylabel='|F| / (rho_f U^2 D^2)')
    ax.legend(fontsize=7, loc='upper center', bbox_to_anchor=(0.5, -0.2), ncol=3)

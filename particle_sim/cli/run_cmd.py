"""`particle-sim run`: the engine headless, no ROS graph (SPEC §6).

Reads the same parameter files as the node (`--params`, `--set NAME=VALUE`), injects every
`--request` file at t = 0, advances the particles in output intervals and writes what was asked:
`--events` (JSON lines, one per event: the fates wall_impact, headwall, exit, invalid, and
rebounds; wall contacts with their impact record),
`--trajectories` (CSV `t,id,x,y,z,vx,vy,vz,diameter`, SI, every `--every` s from t = 0), and
the recordings of the node's `record.*` parameters through the same `RecordingSession`
(`--mcap PATH`, `--bag DIR` and `--rrd PATH` are shorthands for `--set record.mcap=PATH` and so
on): the node's topics particles, events, the requests and /clock, stamped with simulated time;
`record.cloud_rate` thins the recorded particles to that rate of simulated time.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..engine.confinement import describe
from ..engine.request import RequestError, parse_request, request_to_dict
from ..engine.simulation import Simulation
from ..physics.parameters import ParameterError, resolve, scenario
from ..physics.params_file import parse_set, read_params_file

# --mcap, --bag, --rrd: shorthands for --set record.NAME=VALUE
RECORD_SHORTHANDS = ('mcap', 'bag', 'rrd')
TRAJECTORY_COLUMNS = ('t', 'id', 'x', 'y', 'z', 'vx', 'vy', 'vz', 'diameter')


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        'run', help='run the engine headless (no ROS graph)',
        description='Run the particle engine headless on a scenario parameter file.')
    p.add_argument('--params', required=True, metavar='FILE',
                   help='ROS 2 parameter file (msg_configs/*.yaml)')
    p.add_argument('--set', action='append', default=[], metavar='NAME=VALUE',
                   help='override a parameter by its dotted name, e.g. gas.density=0.3')
    p.add_argument('--request', action='append', default=[], metavar='FILE',
                   help='injection request file (YAML or JSON), injected at t = 0')
    stop = p.add_mutually_exclusive_group()
    stop.add_argument('--duration', type=float, metavar='S', help='simulated seconds to run')
    stop.add_argument('--until-done', action='store_true',
                      help='run until every particle has hit a wall, the headwall or exited')
    p.add_argument('--max-time', type=float, metavar='S',
                   help='with --until-done: stop at this simulated time even if particles are '
                        'left (default: 1000 flow times a/U)')
    p.add_argument('--mcap', metavar='PATH',
                   help='record an MCAP bag (the same as --set record.mcap=PATH)')
    p.add_argument('--bag', metavar='DIR', help='record a rosbag2 bag directory, split by '
                   '--set record.max_bag_size=BYTES / record.max_bag_duration=S (the same as '
                   '--set record.bag=DIR)')
    p.add_argument('--rrd', metavar='PATH', help='record a Rerun .rrd, or stream to a viewer\'s '
                   'rerun+http:// URL (the same as --set record.rrd=PATH)')
    p.add_argument('--events', metavar='PATH', help='write particle events as JSON lines')
    p.add_argument('--trajectories', metavar='PATH', help='write live particles as CSV')
    p.add_argument('--every', type=float, metavar='S',
                   help='output interval in simulated seconds (default 1/publish_rate)')
    p.set_defaults(func=run)


class Outputs:
    """The files of one run: `--events` and `--trajectories` (each optional), and the
    recording session of the `record.*` parameters."""

    def __init__(self, args: argparse.Namespace, sim: Simulation, params: dict[str, Any]):
        from ..recording.session import RecordingSession

        self.sim = sim
        self.events = open(args.events, 'w') if args.events else None  # noqa: SIM115
        self.trajectories = None
        if args.trajectories:
            self._traj_file = open(args.trajectories, 'w', newline='')  # noqa: SIM115
            self.trajectories = csv.writer(self._traj_file)
            self.trajectories.writerow(TRAJECTORY_COLUMNS)
        sc = sim.scenario
        self.session = RecordingSession(params, radius=sc.radius, length=sc.length,
                                        kind=sc.kind, clock_ns=lambda: _ns(sim.t),
                                        warn=_warn, info=print)

    def request(self, req_dict: dict, ids: np.ndarray) -> None:
        """A request applied now: the input, and its `injected` event as the node has it."""
        self.session.record('inject', _string(json.dumps(req_dict)))
        self.session.injected('inject', req_dict['label'], ids, self.sim.t, req_dict)

    def frame(self) -> None:
        """The live particles at the simulation's current time."""
        sim, ps = self.sim, self.sim.particles
        t = sim.t
        if self.trajectories is not None and ps.n:
            block = np.column_stack([np.full(ps.n, t), ps.ids[:ps.n], ps.state[:, :ps.n].T,
                                     ps.diameter[:ps.n]])
            for row in block:
                self.trajectories.writerow([repr(float(row[0])), int(row[1]),
                                            *(repr(float(v)) for v in row[2:])])
        self.session.frame(t, ps.state[:, :ps.n], ps.diameter[:ps.n], ps.ids[:ps.n])

    def particle_events(self, batch) -> None:
        dicts = batch.to_dicts()
        if self.events:
            for ev in dicts:
                self.events.write(json.dumps(ev) + '\n')
        self.session.particle_events(self.sim.t, dicts)
        if batch.contact.any():
            self.session.hot_spots(self.sim.t, *self.sim.hot_spots.surface_cells('energy'))

    def close(self) -> list[str]:
        written = []
        for name, handle in (('events', self.events),
                             ('trajectories', getattr(self, '_traj_file', None))):
            if handle:
                handle.close()
                written.append(f'{name}: {handle.name}')
        self.session.close()
        return written


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def _string(text: str) -> bytes:
    from ..recording.session import string_message

    return string_message(text)


def _warn(text: str) -> None:
    print(f'particle-sim run: warning: {text}', file=sys.stderr)


def _load(args: argparse.Namespace) -> dict[str, Any]:
    overrides = read_params_file(args.params)
    for assignment in args.set:
        name, value = parse_set(assignment)
        overrides[name] = value
    for name in RECORD_SHORTHANDS:
        if getattr(args, name) is not None:
            overrides[f'record.{name}'] = getattr(args, name)
    return resolve(overrides)


def run(args: argparse.Namespace) -> int:
    try:
        params = _load(args)
        sc = scenario(params)
    except ParameterError as exc:
        print(f'particle-sim run: error: {exc}', file=sys.stderr)
        return 2
    if args.duration is None and not args.until_done:
        print('particle-sim run: error: give --duration S or --until-done', file=sys.stderr)
        return 2
    sim = Simulation(sc)
    requests = []
    for path in args.request:
        try:
            text = Path(path).read_bytes()
        except OSError as exc:
            print(f'particle-sim run: error: --request {path}: {exc.strerror}', file=sys.stderr)
            return 2
        try:
            requests.append(parse_request(text, sim.request_defaults()))
        except RequestError as exc:
            print(f'particle-sim run: error: --request {path}: {exc}', file=sys.stderr)
            return 2
    every = args.every if args.every else 1.0 / params['publish_rate']
    if every <= 0:
        print('particle-sim run: error: --every must be > 0', file=sys.stderr)
        return 2
    end = args.duration if args.duration is not None else (
        args.max_time if args.max_time else 1000.0 * sc.flow_time())
    try:
        outputs = Outputs(args, sim, params)
    except Exception as exc:  # an unwritable path, mcap and bag together: nothing has run yet
        print(f'particle-sim run: error: {exc}', file=sys.stderr)
        return 2
    fate_steps: list[np.ndarray] = []  # accepted tracer steps of each particle that has gone
    for req in requests:
        outputs.request(request_to_dict(req), sim.inject(req))
    started = time.perf_counter()
    from tqdm import tqdm

    with tqdm(total=end, unit='s(sim)', file=sys.stderr, disable=None, leave=False) as bar:
        outputs.frame()
        before = sim.t
        for batch in sim.run(end, every, args.until_done):
            fate_steps.append(batch.steps)
            outputs.particle_events(batch)
            outputs.frame()
            bar.update(sim.t - before)
            before = sim.t
    written = outputs.close()
    left = sim.particles.n
    counts = outputs.session.tally
    print(f'simulated {sim.t:.6g} s in {time.perf_counter() - started:.1f} s: '
          f'{counts["injected"]} injected, {counts["wall_impact"]} wall impacts, '
          f'{counts["headwall"]} headwall, {counts["exit"]} exits, {counts["invalid"]} invalid, '
          f'{left} still live, {counts["rebound"]} rebounds; {describe(counts)}')
    steps = np.concatenate([*fate_steps, sim.particles.steps[:left]])
    print(f'tracer steps: {steps.mean() if len(steps) else 0.0:.1f} mean, '
          f'{steps.max() if len(steps) else 0} max per particle; {sim.rejected_steps} rejected '
          f'(tolerance {sim.scenario["tolerance"]:g})')
    for line in written + [f'{k}: {params[f"record.{k}"]}' for k in RECORD_SHORTHANDS
                           if params[f'record.{k}']]:
        print(line)
    if args.until_done and left:
        print(f'particle-sim run: warning: {left} particles still live at the time limit '
              f'{end:.6g} s (--max-time)', file=sys.stderr)
        return 1
    return 0

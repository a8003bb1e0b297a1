"""`particle-sim run`: the engine headless, no ROS graph (SPEC §6).

Reads the same parameter files as the node (`--params`, `--set NAME=VALUE`), injects every
`--request` file at t = 0, advances the particles in output intervals and writes what was asked:
`--events` (JSON lines, one per event: the fates wall_impact, headwall, exit, invalid, and
rebounds; wall contacts with their impact record),
`--trajectories` (CSV `t,id,x,y,z,vx,vy,vz,diameter`, SI, every `--every` s from t = 0),
`--mcap` (the node's topics: particles, events, the requests, /clock), `--bag` (the same as a
rosbag2 bag directory, split by `record.max_bag_size` / `record.max_bag_duration` within
`record.max_disk`) and `--rrd` (Rerun). `record.cloud_rate` thins the recorded particles (MCAP,
bag and .rrd) to that rate of simulated time.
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

from ..engine.events import EVENT_TYPES
from ..engine.request import RequestError, parse_request, request_to_dict
from ..engine.simulation import Simulation
from ..engine.stepper import WALL
from ..physics.parameters import ParameterError, resolve, scenario
from ..physics.params_file import parse_set, read_params_file
from ..recording.thinning import FrameThinner

NAMESPACE = '/particle_sim'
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
    bag = p.add_mutually_exclusive_group()
    bag.add_argument('--mcap', metavar='PATH', help='record an MCAP bag')
    bag.add_argument('--bag', metavar='DIR', help='record a rosbag2 bag directory (split by '
                     '--set record.max_bag_size=BYTES / record.max_bag_duration=S)')
    p.add_argument('--rrd', metavar='PATH', help='record a Rerun .rrd')
    p.add_argument('--events', metavar='PATH', help='write particle events as JSON lines')
    p.add_argument('--trajectories', metavar='PATH', help='write live particles as CSV')
    p.add_argument('--every', type=float, metavar='S',
                   help='output interval in simulated seconds (default 1/publish_rate)')
    p.set_defaults(func=run)


class Outputs:
    """The files of one run; each is optional."""

    def __init__(self, args: argparse.Namespace, sim: Simulation, params: dict[str, Any]):
        self.sim = sim
        self.frame_id = params['frame_id']
        self.events = open(args.events, 'w') if args.events else None  # noqa: SIM115
        self.trajectories = None
        if args.trajectories:
            self._traj_file = open(args.trajectories, 'w', newline='')  # noqa: SIM115
            self.trajectories = csv.writer(self._traj_file)
            self.trajectories.writerow(TRAJECTORY_COLUMNS)
        self.mcap = self.rrd = None
        self.cloud_rate = params['record.cloud_rate']
        self._thinner = FrameThinner()
        sc = sim.scenario
        meta = {'particle_sim.parameters': {k: v if isinstance(v, str) else json.dumps(v)
                                            for k, v in params.items()}}
        if args.mcap:
            from ..recording.mcap_writer import McapRecorder

            self.mcap = McapRecorder(args.mcap, metadata=meta)
        if args.bag:
            from ..recording.bag_writer import BagRecorder

            self.mcap = BagRecorder(args.bag, max_bag_size=params['record.max_bag_size'],
                                    max_bag_duration=params['record.max_bag_duration'],
                                    max_disk=params['record.max_disk'],
                                    disk_policy=params['record.disk_policy'], metadata=meta)
        if self.mcap:
            for topic, type_name in ((f'{NAMESPACE}/particles', 'sensor_msgs/msg/PointCloud2'),
                                     (f'{NAMESPACE}/events', 'std_msgs/msg/String'),
                                     (f'{NAMESPACE}/inject', 'std_msgs/msg/String'),
                                     ('/clock', 'rosgraph_msgs/msg/Clock')):
                self.mcap.add_topic(topic, type_name)
        if args.rrd:
            from ..recording.rerun_recorder import RerunRecorder

            self.rrd = RerunRecorder(args.rrd, chamber_radius=sc.radius,
                                     chamber_length=sc.length, kind=sc.kind)
        self.impacts: list[np.ndarray] = []

    def _string(self, topic: str, text: str, t: float) -> None:
        from rclpy.serialization import serialize_message
        from std_msgs.msg import String

        self.mcap.write(topic, serialize_message(String(data=text)), int(round(t * 1e9)))

    def request(self, req_dict: dict, ids: np.ndarray, t: float) -> None:
        """A request applied at t: the input, and its `injected` event as the node has it."""
        if self.mcap:
            self._string(f'{NAMESPACE}/inject', json.dumps(req_dict), t)
            self._string(f'{NAMESPACE}/events', json.dumps({
                'type': 'injected', 'source': 'inject', 'label': req_dict['label'],
                'count': len(ids), 'first_id': int(ids[0]), 'last_id': int(ids[-1]), 't': t,
                'request': req_dict}), t)

    def frame(self, counts: dict[str, int]) -> None:
        """The live particles at the simulation's current time."""
        sim, ps = self.sim, self.sim.particles
        t = sim.t
        cloud_recorded = self._thinner.keep(t, self.cloud_rate)
        if self.trajectories is not None and ps.n:
            block = np.column_stack([np.full(ps.n, t), ps.ids[:ps.n], ps.state[:, :ps.n].T,
                                     ps.diameter[:ps.n]])
            for row in block:
                self.trajectories.writerow([repr(float(row[0])), int(row[1]),
                                            *(repr(float(v)) for v in row[2:])])
        if self.mcap:
            from rclpy.serialization import serialize_message
            from rosgraph_msgs.msg import Clock

            from ..ros.messages import particle_cloud

            stamp = int(round(t * 1e9))
            if cloud_recorded:
                self.mcap.write(f'{NAMESPACE}/particles',
                                particle_cloud(ps.state[:, :ps.n], ps.diameter[:ps.n],
                                               ps.ids[:ps.n], stamp, self.frame_id),
                                stamp)
            clock = Clock()
            clock.clock.sec, clock.clock.nanosec = divmod(stamp, 1_000_000_000)
            self.mcap.write('/clock', serialize_message(clock), stamp)
        if self.rrd and cloud_recorded:
            self.rrd.log_particles(t, ps.positions, ps.diameter[:ps.n], ps.ids[:ps.n])
            injected = counts['injected']
            self.rrd.log_scalars(t, ps.n, counts['wall_impact'],
                                 1.0 - counts['wall_impact'] / injected if injected else 1.0)

    def particle_events(self, batch) -> None:
        dicts = batch.to_dicts()
        for ev in dicts:
            line = json.dumps(ev)
            if self.events:
                self.events.write(line + '\n')
            if self.mcap:
                self._string(f'{NAMESPACE}/events', line, ev['t'])
        if self.rrd:
            wall = batch.kind == WALL
            if wall.any():
                self.impacts.append(batch.state[wall, :3])
                hits = np.vstack(self.impacts)
                self.rrd.log_impacts(self.sim.t, hits, batch.diameter[wall])
            if batch.contact.any():
                self.rrd.log_hot_spots(self.sim.t, *self.sim.hot_spots.surface_cells('energy'))

    def close(self) -> list[str]:
        written = []
        for name, handle in (('events', self.events),
                             ('trajectories', getattr(self, '_traj_file', None))):
            if handle:
                handle.close()
                written.append(f'{name}: {handle.name}')
        for recorder in (self.mcap, self.rrd):
            if recorder is not None:
                recorder.close()
        return written


def _load(args: argparse.Namespace) -> dict[str, Any]:
    overrides = read_params_file(args.params)
    for assignment in args.set:
        name, value = parse_set(assignment)
        overrides[name] = value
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
    except Exception as exc:  # an unwritable output path: nothing has run yet
        print(f'particle-sim run: error: {exc}', file=sys.stderr)
        return 2
    counts = dict.fromkeys(('injected', *EVENT_TYPES.values()), 0)
    fate_steps: list[np.ndarray] = []  # accepted tracer steps of each particle that has gone
    for req in requests:
        ids = sim.inject(req)
        counts['injected'] += len(ids)
        outputs.request(request_to_dict(req), ids, sim.t)
    started = time.perf_counter()
    from tqdm import tqdm

    with tqdm(total=end, unit='s(sim)', file=sys.stderr, disable=None, leave=False) as bar:
        outputs.frame(counts)
        before = sim.t
        for batch in sim.run(end, every, args.until_done):
            for name, k in batch.counts().items():
                counts[name] += k
            fate_steps.append(batch.steps)
            outputs.particle_events(batch)
            outputs.frame(counts)
            bar.update(sim.t - before)
            before = sim.t
    written = outputs.close()
    left = sim.particles.n
    wall = counts['wall_impact']
    injected = counts['injected']
    print(f'simulated {sim.t:.6g} s in {time.perf_counter() - started:.1f} s: '
          f'{injected} injected, {wall} wall impacts, {counts["headwall"]} headwall, '
          f'{counts["exit"]} exits, {counts["invalid"]} invalid, {left} still live, '
          f'{counts["rebound"]} rebounds; '
          f'confinement {1.0 - wall / injected if injected else 1.0:.3f}')
    steps = np.concatenate([*fate_steps, sim.particles.steps[:left]])
    print(f'tracer steps: {steps.mean() if len(steps) else 0.0:.1f} mean, '
          f'{steps.max() if len(steps) else 0} max per particle; {sim.rejected_steps} rejected '
          f'(tolerance {sim.scenario["tolerance"]:g})')
    for line in written + [f'{k}: {v}' for k, v in (('mcap', args.mcap), ('bag', args.bag),
                                                    ('rrd', args.rrd)) if v]:
        print(line)
    if args.until_done and left:
        print(f'particle-sim run: warning: {left} particles still live at the time limit '
              f'{end:.6g} s (--max-time)', file=sys.stderr)
        return 1
    return 0

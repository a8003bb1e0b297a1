"""Recording benchmark (SPEC §7 node target): the cost of recording 100 000 particles at 30 Hz.

    .venv/bin/python bench/recording.py --n 100000 --frames 300 [--json]

Frames are real engine states: n particles of the BV reference case (r/a uniform in area on
[0.05, 0.95], z/a on [0.5, 4.0], D log-uniform 1-50 um), advanced by `--dt` between frames
(untimed; a short dt keeps all n alive), so positions and velocities compress as a run's do.
Per frame, each timed on its own (median and p99 over the frames):

- `cloud`: building the PointCloud2 CDR bytes (`recording.point_cloud.particle_cloud`), which
  the node needs to publish whether or not it records;
- `mcap write`: `McapRecorder.write` of those bytes (the caller's cost: the threaded writer only
  queues them);
- `mcap writer thread`: the same frames through a synchronous `mcap` Writer with the recorder's
  settings (zstd, 1 MiB chunks): the compression and I/O the background thread does per frame,
  on the other core;
- `rerun log_particles`: `RerunRecorder.log_particles` (positions, colours, radii, ids).

Sizes: bytes per particle-frame on disk (file size / (frames x n)) of the MCAP and the .rrd, and
the MCAP's compression ratio (uncompressed / compressed chunk bytes, from its chunk index).
`--json` prints one JSON object on the last line.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from particle_sim.engine.simulation import Simulation
from particle_sim.physics.parameters import scenario
from particle_sim.physics.params_file import read_params_file
from particle_sim.recording import McapRecorder, RerunRecorder
from particle_sim.recording.point_cloud import particle_cloud
from particle_sim.recording.schemas import message_definition

REPO = Path(__file__).resolve().parents[1]
REFERENCE = REPO / 'msg_configs' / 'bv_reference.yaml'
TOPIC = '/particle_sim/particles'
CLOUD_TYPE = 'sensor_msgs/msg/PointCloud2'
TICK_BUDGET_MS = 1e3 / 30


def make_simulation(n: int, seed: int = 0) -> Simulation:
    over = read_params_file(REFERENCE)
    over['max_particles'] = n
    sim = Simulation(scenario(over))
    rng = np.random.default_rng(seed)
    a, length = sim.scenario.radius, sim.scenario.length
    r = a * np.sqrt(rng.uniform(0.05**2, 0.95**2, n))
    theta = rng.uniform(0.0, 2 * np.pi, n)
    z = a * rng.uniform(0.5, 4.0, n)
    assert z.max() < length
    pos = np.column_stack([r * np.cos(theta), r * np.sin(theta), z])
    dia = np.exp(rng.uniform(np.log(1e-6), np.log(50e-6), n))
    rho = sim.scenario.particle_density(100.0)
    sim.add_particles(pos, None, dia, np.full(n, rho))
    return sim


def stats(ms: list[float]) -> dict[str, float]:
    a = np.asarray(ms)
    return {'median_ms': float(np.median(a)), 'p99_ms': float(np.percentile(a, 99)),
            'max_ms': float(a.max())}


def run(n: int, frames: int, dt: float, out_dir: Path) -> dict:
    sim = make_simulation(n)
    sc = sim.scenario
    sim.advance(dt)  # compile
    timings: dict[str, list[float]] = {'cloud': [], 'mcap_write': [], 'mcap_writer_thread': [],
                                       'rerun_log_particles': [], 'engine_advance': []}
    mcap_path, sync_path, rrd_path = (out_dir / 'bench.mcap', out_dir / 'sync.mcap',
                                      out_dir / 'bench.rrd')
    bag = McapRecorder(mcap_path)
    bag.add_topic(TOPIC, CLOUD_TYPE)
    rrd = RerunRecorder(rrd_path, chamber_radius=sc.radius, chamber_length=sc.length, kind='bv')
    sync_file = open(sync_path, 'wb')  # noqa: SIM115
    sync = Writer(sync_file, chunk_size=1 << 20, compression=CompressionType.ZSTD)
    sync.start(profile='ros2', library='bench')
    schema = sync.register_schema(CLOUD_TYPE, 'ros2msg', message_definition(CLOUD_TYPE).encode())
    channel = sync.register_channel(TOPIC, 'cdr', schema)
    live = []
    for frame in range(frames):
        t0 = time.perf_counter()
        sim.advance(dt)
        t1 = time.perf_counter()
        ps = sim.particles
        stamp = int(round(sim.t * 1e9))
        data = particle_cloud(ps.state, ps.diameter, ps.ids[:ps.n], stamp, 'chamber')
        t2 = time.perf_counter()
        bag.write(TOPIC, data, stamp)
        t3 = time.perf_counter()
        rrd.log_particles(sim.t, ps.positions, ps.diameter[:ps.n], ps.ids[:ps.n])
        t4 = time.perf_counter()
        sync.add_message(channel, stamp, data, stamp, frame)
        t5 = time.perf_counter()
        for name, (a, b) in (('engine_advance', (t0, t1)), ('cloud', (t1, t2)),
                             ('mcap_write', (t2, t3)), ('rerun_log_particles', (t3, t4)),
                             ('mcap_writer_thread', (t4, t5))):
            timings[name].append(1e3 * (b - a))
        live.append(ps.n)
    t0 = time.perf_counter()
    bag.close()
    drain_ms = 1e3 * (time.perf_counter() - t0)
    rrd.close()
    sync.finish()
    sync_file.close()
    with open(mcap_path, 'rb') as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    uncompressed = sum(c.uncompressed_size for c in chunks)
    compressed = sum(c.compressed_size for c in chunks)
    particle_frames = float(sum(live))
    result = {
        'n': n, 'frames': frames, 'dt': dt, 'min_live': int(min(live)),
        'timings': {name: stats(ms) for name, ms in timings.items()},
        'mcap_close_drain_ms': drain_ms,
        'mcap_bytes_per_particle_frame': mcap_path.stat().st_size / particle_frames,
        'cdr_bytes_per_particle_frame': len(data) / ps.n,
        'mcap_compression_ratio': uncompressed / compressed,
        'rrd_bytes_per_particle_frame': rrd_path.stat().st_size / particle_frames,
        'mcap_size_mb': mcap_path.stat().st_size / 1e6,
        'rrd_size_mb': rrd_path.stat().st_size / 1e6,
    }
    t = result['timings']
    result['tick_recording_ms'] = {
        key: t['cloud'][key] + t['mcap_write'][key] + t['rerun_log_particles'][key]
        for key in ('median_ms', 'p99_ms')}
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--n', type=int, default=100_000)
    parser.add_argument('--frames', type=int, default=300)
    parser.add_argument('--dt', type=float, default=1e-6, help='simulated s between frames')
    parser.add_argument('--out', type=Path, help='directory for the files (default: temporary)')
    parser.add_argument('--json', action='store_true')
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out or Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        result = run(args.n, args.frames, args.dt, out)
    result['machine'] = {'date': datetime.date.today().isoformat(),
                         'cpu': platform.processor() or platform.machine(),
                         'cores': os.cpu_count(), 'load_1min': os.getloadavg()[0],
                         'python': sys.version.split()[0]}
    print(f"n = {result['n']}, {result['frames']} frames (min live {result['min_live']})")
    print('| per frame | median ms | p99 ms |')
    print('|---|---|---|')
    for name, s in result['timings'].items():
        print(f"| {name} | {s['median_ms']:.2f} | {s['p99_ms']:.2f} |")
    rec = result['tick_recording_ms']
    print(f"| cloud + mcap write + rerun log | {rec['median_ms']:.2f} | {rec['p99_ms']:.2f} |")
    print(f"MCAP {result['mcap_bytes_per_particle_frame']:.2f} B/particle-frame "
          f"(CDR {result['cdr_bytes_per_particle_frame']:.2f}), compression "
          f"{result['mcap_compression_ratio']:.2f}x, close drained in "
          f"{result['mcap_close_drain_ms']:.0f} ms; rrd "
          f"{result['rrd_bytes_per_particle_frame']:.2f} B/particle-frame; budget "
          f"{TICK_BUDGET_MS:.1f} ms")
    if args.json:
        print(json.dumps(result))
    return 0


if __name__ == '__main__':
    sys.exit(main())

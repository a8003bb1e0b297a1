"""The `particle_sim` node: the engine on a wall-clock timer, injection in, particles out.

Each tick (`publish_rate`, steady wall clock): apply the injection requests queued since the
last tick, advance the engine by `real_time_factor / publish_rate` simulated seconds (unless
paused), publish /clock, `~/particles` and `~/events`, and at their own rates `~/markers` and
/diagnostics. A tick that overruns its period is not queued: rcl skips the missed periods, and
the achieved real-time factor in /diagnostics shows it. Header stamps are simulation time.

QoS (all reliable, volatile unless said):
- `~/particles` depth 5: reliable, so a bag or a test sees every frame while the queue stays
  shallow (a slow subscriber gets the newest frames, not a growing backlog); best-effort
  subscribers (RViz's sensor preset) match too.
- `~/markers` depth 2 for particles/trails/impacts, plus a second, transient-local depth-1
  publisher on the same topic for the chamber outline (latched: a late RViz still gets it).
- `~/events` depth 1000: a boundary crossing of many particles arrives as a burst.
- `/diagnostics` depth 10, `/clock` depth 1, inputs depth 100 (`~/inject_cloud` 10).

Recording: with `record.mcap` set, every published message is written to the MCAP as the bytes
that were published, with the wall clock as log time, and every injection input as received;
with `record.rrd` set, particles, trails, impacts and the live/impact/confinement series go to a
Rerun recording. Both are closed on shutdown.
"""

from __future__ import annotations

import json
import time
from collections import deque
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import MarkerArray

from ..engine.particles import CapacityError
from ..engine.request import RequestError, parse_request, request_to_dict
from ..engine.simulation import Simulation
from ..engine.stepper import EXIT, HEADWALL, WALL
from ..physics.parameters import ParameterError, scenario
from . import messages
from .cdr import CdrWriter
from .parameters import check_changes, declare_parameters

MAX_QUEUED_REQUESTS = 1000
TICK_WINDOW = 300  # ticks in the tick-time percentiles
RTF_WINDOW = 2.0  # s of wall time for the achieved real-time factor
DIAGNOSTICS_PERIOD = 1.0  # s
# The recorder compresses each chunk in the tick; at 100k particles (3.2 MB a frame, 30 Hz) zstd
# takes the 99th-percentile tick past the period, lz4 does not (bench/node.py).
MCAP_COMPRESSION = 'lz4'

CLOUD_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
MARKER_QOS = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE)
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
EVENT_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
DIAGNOSTICS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
CLOCK_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
INPUT_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
CLOUD_INPUT_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def _string_bytes(text: str) -> bytes:
    w = CdrWriter()
    w.string(text)
    return w.bytes()


class ParticleSimNode(Node):
    """Holds a Simulation and serves it on ROS topics and services (SPEC §4)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('particle_sim', **kwargs)
        params = declare_parameters(self)
        self.sim = Simulation(scenario(params))
        self.frame_id = params['frame_id']
        self.paused = False
        self.counts = dict.fromkeys(('injected', 'rejected', 'dropped', 'wall_impact',
                                     'headwall', 'exit'), 0)
        self._queue: deque[tuple[str, str, Any]] = deque()
        self._impacts = np.zeros((0, 3))
        self._impact_diameters = np.zeros(0)
        self._trails = messages.Trails(params['trail_length'])
        self._tick_ms: deque[float] = deque(maxlen=TICK_WINDOW)
        self._progress: deque[tuple[float, float]] = deque()
        self._next_markers = 0.0
        self._next_diagnostics = 0.0
        self._mcap, self._rrd = self._open_recorders(params)

        self._pub_particles = self._publisher(PointCloud2, '~/particles', CLOUD_QOS)
        self._pub_markers = self._publisher(MarkerArray, '~/markers', MARKER_QOS)
        self._pub_chamber = self.create_publisher(MarkerArray, '~/markers', LATCHED_QOS)
        self._pub_events = self._publisher(String, '~/events', EVENT_QOS)
        self._pub_diagnostics = self._publisher(DiagnosticArray, '/diagnostics', DIAGNOSTICS_QOS)
        self._pub_clock = self._publisher(ClockMsg, '/clock', CLOCK_QOS)

        self._sub_inject = self.create_subscription(String, '~/inject', self._on_inject,
                                                    INPUT_QOS)
        self._sub_cloud = self.create_subscription(PointCloud2, '~/inject_cloud',
                                                   self._on_inject_cloud, CLOUD_INPUT_QOS)
        self._sub_clicked = self.create_subscription(PointStamped, '/clicked_point',
                                                     self._on_clicked_point, INPUT_QOS)
        for sub, type_name in ((self._sub_inject, 'std_msgs/msg/String'),
                               (self._sub_cloud, 'sensor_msgs/msg/PointCloud2'),
                               (self._sub_clicked, 'geometry_msgs/msg/PointStamped')):
            self._record_topic(sub.topic_name, type_name, INPUT_QOS)

        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(Trigger, '~/clear', self._on_clear)
        self.create_service(SetBool, '~/pause', self._on_pause)

        self._wall_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self._timer = self._create_tick_timer()
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self._publish_chamber()
        sc = self.sim.scenario
        self.get_logger().info(
            f'{sc.kind} chamber a = {sc.radius} m, L/a = {sc.length_ratio}, rho_f = '
            f'{sc.gas_density:.4g} kg/m^3 ({sc.gas_density_source}); {self._rate()} Hz, '
            f'real-time factor {self._param("real_time_factor")}')

    # -- set-up ---------------------------------------------------------------------------------

    def _param(self, name: str) -> Any:
        return self.sim.scenario[name]

    def _rate(self) -> float:
        return self._param('publish_rate')

    def _create_tick_timer(self):
        return self.create_timer(1.0 / self._rate(), self._on_tick, clock=self._wall_clock)

    def _open_recorders(self, params: dict[str, Any]):
        mcap = rrd = None
        if params['record.mcap']:
            from ..recording.mcap_writer import McapRecorder

            meta = {name: value if isinstance(value, str) else json.dumps(value)
                    for name, value in params.items()}
            mcap = McapRecorder(params['record.mcap'], compression=MCAP_COMPRESSION,
                                metadata={'particle_sim.parameters': meta})
        if params['record.rrd']:
            from ..recording.rerun_recorder import RerunRecorder

            sc = self.sim.scenario
            rrd = RerunRecorder(params['record.rrd'], chamber_radius=sc.radius,
                                chamber_length=sc.length, kind=sc.kind)
        return mcap, rrd

    def _record_topic(self, topic: str, type_name: str, qos: QoSProfile) -> None:
        if self._mcap is None:
            return
        from ..recording.mcap_writer import qos_profile_yaml

        self._mcap.add_topic(topic, type_name, qos_profile_yaml(
            depth=qos.depth,
            durability='transient_local'
            if qos.durability == DurabilityPolicy.TRANSIENT_LOCAL else 'volatile'))

    def _publisher(self, msg_type, topic: str, qos: QoSProfile):
        pub = self.create_publisher(msg_type, topic, qos)
        module = msg_type.__module__.split('.')[0]
        self._record_topic(pub.topic_name, f'{module}/msg/{msg_type.__name__}', qos)
        return pub

    def close_recorders(self) -> None:
        """Finish the MCAP and the .rrd (idempotent)."""
        for recorder in (self._mcap, self._rrd):
            if recorder is not None:
                recorder.close()

    # -- output ---------------------------------------------------------------------------------

    def _send(self, pub, data: bytes) -> None:
        """Publish CDR bytes and record the same bytes."""
        pub.publish(data)
        if self._mcap is not None:
            self._mcap.write(pub.topic_name, data, time.time_ns())

    def _record_input(self, sub, msg) -> None:
        if self._mcap is not None:
            self._mcap.write(sub.topic_name, serialize_message(msg), time.time_ns())

    def _event(self, event: dict[str, Any]) -> None:
        self._send(self._pub_events, _string_bytes(json.dumps(event)))

    def _reject(self, source: str, field: str, reason: str, label: str = '') -> None:
        self.counts['rejected'] += 1
        self.get_logger().warning(f'{source}: rejected ({field or "request"}: {reason})')
        self._event({'type': 'rejected', 'source': source, 'field': field, 'reason': reason,
                     'label': label, 't': self.sim.t})

    def _publish_chamber(self) -> None:
        sc = self.sim.scenario
        specs = messages.chamber_outline(sc.radius, sc.length)
        self._send(self._pub_chamber, messages.marker_array(specs, _ns(self.sim.t),
                                                            self.frame_id))

    def _publish_markers(self, stamp: int) -> None:
        ps = self.sim.particles
        radius = self.sim.scenario.radius
        cap = self._param('markers.max_particles')
        specs = [messages.sphere_list('particles', ps.state[:3, :ps.n].T, ps.diameter[:ps.n],
                                      cap, radius),
                 messages.sphere_list('wall_impacts', self._impacts, self._impact_diameters,
                                      cap, radius)]
        if self._param('trail_length') > 1:
            specs.append(self._trails.marker(radius))
        self._send(self._pub_markers, messages.marker_array(specs, stamp, self.frame_id))
        if self._rrd is not None and self._param('trail_length') > 1:
            seg = self._trails.segments().reshape(-1, 2, 3)
            self._rrd.log_trails(self.sim.t, list(seg))

    def _publish_diagnostics(self, stamp: int) -> None:
        ticks = np.array(self._tick_ms) if self._tick_ms else np.zeros(1)
        p50, p99 = np.percentile(ticks, [50, 99])
        achieved = self._achieved_rtf()
        period_ms = 1e3 / self._rate()
        requested = self._param('real_time_factor')
        ok = self.paused or (p99 <= period_ms and achieved >= 0.9 * requested)
        values = {
            'live_particles': self.sim.particles.n, 'sim_time_s': f'{self.sim.t:.6f}',
            'tick_ms_p50': f'{p50:.3f}', 'tick_ms_p99': f'{p99:.3f}',
            'tick_period_ms': f'{period_ms:.3f}', 'real_time_factor': requested,
            'real_time_factor_achieved': f'{achieved:.4g}', 'paused': self.paused,
            'injected': self.counts['injected'], 'rejected_requests': self.counts['rejected'],
            'dropped_requests': self.counts['dropped'], 'queued_requests': len(self._queue),
            'wall_impacts': self.counts['wall_impact'], 'headwall': self.counts['headwall'],
            'exits': self.counts['exit'],
        }
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK if ok else DiagnosticStatus.WARN,
            name='particle_sim: simulation', hardware_id='particle_sim',
            message='ok' if ok else 'falling behind real time',
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        self._send(self._pub_diagnostics, serialize_message(msg))

    def _achieved_rtf(self) -> float:
        if self.paused or len(self._progress) < 2:
            return 0.0
        (w0, t0), (w1, t1) = self._progress[0], self._progress[-1]
        return (t1 - t0) / (w1 - w0) if w1 > w0 else 0.0

    def _publish_events(self, batch) -> None:
        if not len(batch):
            return
        for kind, name in ((WALL, 'wall_impact'), (HEADWALL, 'headwall'), (EXIT, 'exit')):
            self.counts[name] += batch.count(kind)
        wall = batch.kind == WALL
        if wall.any():
            cap = max(self._param('markers.max_particles'), 1)
            self._impacts = np.concatenate([self._impacts, batch.state[wall, :3]])[-cap:]
            self._impact_diameters = np.concatenate(
                [self._impact_diameters, batch.diameter[wall]])[-cap:]
            if self._rrd is not None:
                self._rrd.log_impacts(self.sim.t, batch.state[wall, :3], batch.diameter[wall])
        for event in batch.to_dicts():
            self._event(event)

    # -- the tick -------------------------------------------------------------------------------

    def _on_tick(self) -> None:
        start = time.perf_counter()
        self._apply_requests()
        if not self.paused:
            self._publish_events(self.sim.advance(self._param('real_time_factor') / self._rate()))
        sim, ps = self.sim, self.sim.particles
        stamp = _ns(sim.t)
        clock = ClockMsg()
        clock.clock.sec, clock.clock.nanosec = divmod(stamp, 1_000_000_000)
        self._send(self._pub_clock, serialize_message(clock))
        self._send(self._pub_particles, messages.particle_cloud(
            ps.state, ps.diameter, ps.ids[:ps.n], stamp, self.frame_id))
        self._trails.update(ps.ids[:ps.n], ps.state[:3, :ps.n])
        if self._rrd is not None:
            self._record_rrd()
        wall = time.monotonic()
        self._progress.append((wall, sim.t))
        while wall - self._progress[0][0] > RTF_WINDOW:
            self._progress.popleft()
        if wall >= self._next_markers:
            self._next_markers = wall + 1.0 / self._param('markers.rate')
            self._publish_markers(stamp)
        if wall >= self._next_diagnostics:
            self._next_diagnostics = wall + DIAGNOSTICS_PERIOD
            self._publish_diagnostics(stamp)
        self._tick_ms.append(1e3 * (time.perf_counter() - start))

    def _record_rrd(self) -> None:
        ps, t = self.sim.particles, self.sim.t
        self._rrd.log_particles(t, ps.positions, ps.diameter[:ps.n], ps.ids[:ps.n])
        seen = self.counts['injected']
        impacts = self.counts['wall_impact']
        self._rrd.log_scalars(t, ps.n, impacts, 1.0 - impacts / seen if seen else 1.0)

    def _apply_requests(self) -> None:
        while self._queue:
            source, label, payload = self._queue.popleft()
            try:
                if source == 'inject':
                    ids = self.sim.inject(payload)
                else:
                    ids = self.sim.add_particles(*payload, label=label)
            except CapacityError as exc:
                self._reject(source, 'count', str(exc), label)
                continue
            self.counts['injected'] += len(ids)
            self._event({'type': 'injected', 'source': source, 'label': label,
                         'count': len(ids), 'first_id': int(ids[0]), 'last_id': int(ids[-1]),
                         't': self.sim.t})

    def _enqueue(self, source: str, label: str, payload: Any) -> None:
        if len(self._queue) >= MAX_QUEUED_REQUESTS:
            self.counts['dropped'] += 1
            self.get_logger().warning(f'{source}: request dropped, {MAX_QUEUED_REQUESTS} queued',
                                      throttle_duration_sec=1.0)
            return
        self._queue.append((source, label, payload))

    # -- inputs ---------------------------------------------------------------------------------

    def _on_inject(self, msg: String) -> None:
        self._record_input(self._sub_inject, msg)
        try:
            request = parse_request(msg.data, self.sim.request_defaults())
        except RequestError as exc:
            self._reject('inject', exc.field, exc.reason)
            return
        self.get_logger().debug(f'inject: {request_to_dict(request)}')
        self._enqueue('inject', request.label, request)

    def _inside(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> tuple[str, str] | None:
        """(field, reason) if a point is not strictly inside the chamber, else None."""
        sc = self.sim.scenario
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y)) and np.all(np.isfinite(z))):
            return 'x, y, z', 'must be finite'
        if np.any(np.hypot(x, y) >= sc.radius):
            return 'x, y', f'outside the chamber (r >= a = {sc.radius} m)'
        if np.any((z <= 0.0) | (z >= sc.length)):
            return 'z', f'outside the chamber (z must be in (0, L = {sc.length} m))'
        return None

    def _on_inject_cloud(self, msg: PointCloud2) -> None:
        self._record_input(self._sub_cloud, msg)
        try:
            payload = self._cloud_particles(msg)
        except messages.CloudError as exc:
            self._reject('inject_cloud', exc.field, exc.reason)
            return
        self._enqueue('inject_cloud', 'inject_cloud', payload)

    def _cloud_particles(self, msg: PointCloud2):
        """(positions, velocities or None, diameters, densities) of a cloud, or CloudError."""
        if msg.header.frame_id != self.frame_id:
            raise messages.CloudError('header.frame_id', f'{msg.header.frame_id!r} is not '
                                      f'{self.frame_id!r}')
        f = messages.cloud_to_arrays(msg)
        for name in ('x', 'y', 'z'):
            if name not in f:
                raise messages.CloudError(name, 'missing (x, y, z are required)')
        k = len(f['x'])
        if k == 0:
            raise messages.CloudError('width', 'no points')
        cap = self._param('max_request_count')
        if k > cap:
            raise messages.CloudError('width', f'{k} points exceed max_request_count {cap}')
        outside = self._inside(f['x'], f['y'], f['z'])
        if outside:
            raise messages.CloudError(*outside)
        given = [name for name in ('vx', 'vy', 'vz') if name in f]
        velocities = None
        if given:
            if len(given) < 3:
                missing = next(n for n in ('vx', 'vy', 'vz') if n not in f)
                raise messages.CloudError(missing, 'missing (give all of vx, vy, vz or none)')
            velocities = np.column_stack([f['vx'], f['vy'], f['vz']])
            if not np.all(np.isfinite(velocities)):
                raise messages.CloudError('vx, vy, vz', 'must be finite')
        sc = self.sim.scenario
        diameters = f.get('diameter', np.full(k, sc['particle.diameter']))
        if not np.all((diameters > 0.0) & (diameters <= 1e-2)):
            raise messages.CloudError('diameter', 'must be in (0, 0.01] m')
        densities = f.get('density', np.full(k, sc.particle_density(sc['particle.density_ratio'])))
        if not np.all(np.isfinite(densities) & (densities > 0.0)):
            raise messages.CloudError('density', 'must be positive and finite')
        positions = np.column_stack([f['x'], f['y'], f['z']])
        return positions, velocities, diameters, densities

    def _on_clicked_point(self, msg: PointStamped) -> None:
        self._record_input(self._sub_clicked, msg)
        if msg.header.frame_id != self.frame_id:
            self._reject('clicked_point', 'header.frame_id',
                         f'{msg.header.frame_id!r} is not {self.frame_id!r}')
            return
        p = msg.point
        outside = self._inside(np.array([p.x]), np.array([p.y]), np.array([p.z]))
        if outside:
            self._reject('clicked_point', 'point', outside[1])
            return
        sc = self.sim.scenario
        self._enqueue('clicked_point', 'clicked_point', (
            np.array([[p.x, p.y, p.z]]), None, np.array([sc['particle.diameter']]),
            np.array([sc.particle_density(sc['particle.density_ratio'])])))

    # -- services -------------------------------------------------------------------------------

    def _forget_particles(self) -> None:
        self._impacts = np.zeros((0, 3))
        self._impact_diameters = np.zeros(0)
        self._trails = messages.Trails(self._param('trail_length'))
        self._progress.clear()
        self._publish_chamber()

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response):
        self.sim.reset()
        self.counts.update(dict.fromkeys(self.counts, 0))
        self._forget_particles()
        response.success, response.message = True, 'reset: no particles, simulation time 0'
        return response

    def _on_clear(self, request: Trigger.Request, response: Trigger.Response):
        self.sim.clear()
        self._forget_particles()
        response.success = True
        response.message = f'cleared at simulation time {self.sim.t:.6f} s'
        return response

    def _on_pause(self, request: SetBool.Request, response: SetBool.Response):
        self.paused = bool(request.data)
        self._progress.clear()
        response.success, response.message = True, 'paused' if self.paused else 'running'
        return response

    # -- parameters -----------------------------------------------------------------------------

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        try:
            check_changes(parameters, self.sim.scenario.params)
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, parameters) -> None:
        changes = check_changes(parameters, self.sim.scenario.params)
        if not changes:
            return
        self.sim.update(changes)
        if 'publish_rate' in changes:
            self.destroy_timer(self._timer)
            self._timer = self._create_tick_timer()
        if 'trail_length' in changes:
            self._trails = messages.Trails(changes['trail_length'])
        if 'real_time_factor' in changes or 'publish_rate' in changes:
            self._progress.clear()
        self.get_logger().info(f'parameters changed: {changes}')


def main(args: list[str] | None = None) -> None:
    """`ros2 run particle_sim particle_sim_node`: spin until Ctrl-C or SIGTERM, then close.

    rclpy's default signal handlers turn SIGINT and SIGTERM into a context shutdown, which ends
    `spin` with ExternalShutdownException; the recorders are closed either way.
    """
    rclpy.init(args=args)
    node = None
    try:
        node = ParticleSimNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParameterError as exc:
        rclpy.logging.get_logger('particle_sim').fatal(f'bad parameter {exc}')
        raise SystemExit(2) from None
    finally:
        if node is not None:
            node.close_recorders()
            node.destroy_node()
        rclpy.try_shutdown()


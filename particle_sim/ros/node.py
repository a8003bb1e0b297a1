"""The `particle_sim` node: the engine on a wall-clock timer, injection in, particles out.

Each tick (`publish_rate`, steady wall clock): apply the injection requests queued since the
last tick (for at most `REQUEST_BUDGET` of the period), advance the engine by
`real_time_factor / publish_rate` simulated seconds (unless paused; less when the engine would
take more than `ENGINE_BUDGET` of the period: the tick stays bounded and the achieved real-time
factor falls), publish /clock,
`~/particles` and `~/events`, and at their own rates `~/markers` and /diagnostics. A tick that
overruns its period is not queued: rcl skips the missed periods, and the achieved real-time
factor in /diagnostics shows it. Header stamps are simulation time.

QoS (all reliable, volatile unless said):
- `~/particles` depth 5: reliable, so a bag or a test sees every frame while the queue stays
  shallow (a slow subscriber gets the newest frames, not a growing backlog); best-effort
  subscribers (RViz's sensor preset) match too.
- `~/markers` depth 2 for particles/trails/impacts/fates, plus a second, transient-local depth-1
  publisher on the same topic for the chamber outline (latched: a late RViz still gets it).
- `~/events` depth 1000: a boundary crossing of many particles arrives as a burst.
- `/diagnostics` depth 10, `/clock` depth 1; `~/inject`, `~/inject_cloud` and
  `/clicked_point` reliable and KEEP_ALL: a flood waits in the reader (and DDS slows a reliable
  sender) while a tick runs, instead of being overwritten unseen (a request the node never
  takes is one it cannot count: a depth-100 `~/inject_cloud` lost 200 of 477 clouds of a flood
  on a loaded machine, issue 17).

Hostile input and overload (SPEC §4): every input is validated in its callback; a refusal is a
`rejected` event naming the field and the reason, a warning in the log and a count in
/diagnostics (`rejected_requests`, and per source and field `rejected.<source>.<field>`). Valid
requests wait in a queue of at most `MAX_QUEUED_REQUESTS`; a request arriving at a full queue is
dropped unparsed (counted in `dropped_requests`, the /diagnostics status says "shedding"). A
tick applies queued requests for at most `REQUEST_BUDGET` of its period and leaves the rest
queued, so a flood costs requests, not the tick rate. Every request received is injected,
rejected or dropped, and /diagnostics counts all four (`requests_received` = `requests_injected`
+ `rejected_requests` + `dropped_requests` once the queue is empty). A particle whose state
becomes non-finite is removed by the engine with an `invalid` event (counted as `invalid`).

Control events: besides the particle and request events, `~/events` announces what changes the
run from outside, at the simulation time it takes effect: `parameters` (the accepted changes),
`reset`, `clear` and `pause`. With the `injected` events (source, label, ids, simulation time of
application) they make a recorded bag re-simulable (`particle-sim replay --resimulate`).

Recording: with `record.mcap` set, every published message is written to the MCAP as the bytes
that were published, with the wall clock as log time, and every injection input as received;
`record.bag` writes the same messages to a rosbag2 bag directory split by `record.max_bag_size` /
`record.max_bag_duration` (the latched outline repeated in every split), within `record.max_disk`
(`record.disk_policy`: splits deleted or recording stopped, announced on `~/events`, counted in
/diagnostics); `record.cloud_rate` thins the recorded `~/particles` (and the .rrd's particles)
to that rate of wall time, never the published stream;
with `record.rrd` set, particles, trails, impacts and the live/impact/confinement series go to a
Rerun recording. Both are closed on shutdown (SIGINT, SIGTERM). A recording that cannot be
opened stops the node at start (exit status 2, "cannot record: ..." in the log); one that fails
while running (disk full) is reported (error log, a `recording_failed` event, `recording` in
/diagnostics) and stopped, while the simulation goes on.
"""

from __future__ import annotations

import json
import math
import time
from collections import Counter, deque
from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import MarkerArray

from ..engine.particles import CapacityError
from ..engine.request import RequestError, parse_request, request_to_dict
from ..engine.simulation import Simulation
from ..engine.stepper import EXIT, HEADWALL, INVALID, WALL
from ..physics.parameters import ParameterError, scenario
from ..recording.mcap_writer import RecordingError
from ..recording.thinning import FrameThinner
from . import messages
from .cdr import CdrWriter
from .node_start import StartUp
from .parameters import check_changes, declare_parameters

MAX_QUEUED_REQUESTS = 1000
REQUEST_BUDGET = 0.25  # fraction of the tick period spent applying queued requests
ENGINE_BUDGET = 0.5  # fraction of the tick period the engine may take to advance
MAX_TICK_DIVISION = 20  # a slowed tick advances at least the nominal step over 2^this
# Tracer steps per particle in an advance below which a shorter advance saves nothing: every
# particle takes at least one step to reach the tick's time (bench/soak.py: at ~15 000 live
# particles one step each filled the budget, and shortening the advance drove the achieved
# real-time factor to 1e-9 without making the tick any shorter).
MIN_STEPS_TO_DIVIDE = 1.5
MAX_REJECTION_KEYS = 64  # distinct (source, field) counters; field names come from the input
# Log lines per source and second before the rest are summarised. rclpy's logger inspects the
# caller's frame on every call (~0.3 ms, even when throttled), so a flood must not reach it.
LOG_BURST = 10
TICK_WINDOW = 300  # ticks in the tick-time percentiles
RTF_WINDOW = 2.0  # s of wall time for the achieved real-time factor
DIAGNOSTICS_PERIOD = 1.0  # s
# Wall-clock seconds a particle's end point stays in the `fates` markers, so that a particle that
# ends within its first tick (never in a published cloud) is still seen where it went.
FATE_MARKER_S = 1.0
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
# Inputs keep all samples: a reliable sender that outruns the node is slowed by DDS flow control
# instead of having its requests overwritten unread in a full reader.
INPUT_QOS = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_ALL,
                       reliability=ReliabilityPolicy.RELIABLE)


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
        self.sim.warm_up()  # compile the tracer now, before services are up, not in a tick
        self.frame_id = params['frame_id']
        self.paused = False
        self.counts = dict.fromkeys(('received', 'injected_requests', 'injected', 'rejected',
                                     'dropped', 'wall_impact', 'headwall', 'exit', 'invalid'),
                                    0)
        self._rejections: Counter[str] = Counter()
        self._dropped_reported = 0
        self._recording_error = ''
        self._log_window: dict[str, list[float | int]] = {}  # source -> [start, lines, held]
        self._queue: deque[tuple[str, str, Any]] = deque()
        self._impacts = np.zeros((0, 3))
        self._impact_diameters = np.zeros(0)
        self._fates: deque[tuple[float, np.ndarray, np.ndarray]] = deque()  # wall s, (k,3), (k,)
        self._trails = messages.Trails(params['trail_length'])
        self._tick_ms: deque[float] = deque(maxlen=TICK_WINDOW)
        self._tick_steps: deque[tuple[int, int]] = deque(maxlen=TICK_WINDOW)  # accepted, rejected
        self._tick_division = 0  # a tick advances the nominal step over 2^this (_advance)
        self._tick_interval_ms: deque[float] = deque(maxlen=TICK_WINDOW)
        self._last_tick = 0.0
        self._progress: deque[tuple[float, float]] = deque()
        self._next_markers = 0.0
        self._next_diagnostics = 0.0
        self._cloud_thinner = FrameThinner()  # record.cloud_rate, in wall time
        self._mcap, self._rrd = self._open_recorders(params)

        self._pub_particles = self._publisher(PointCloud2, '~/particles', CLOUD_QOS)
        self._pub_markers, self._pub_chamber = self._publisher(
            MarkerArray, '~/markers', MARKER_QOS, LATCHED_QOS)
        self._pub_events = self._publisher(String, '~/events', EVENT_QOS)
        self._pub_diagnostics = self._publisher(DiagnosticArray, '/diagnostics', DIAGNOSTICS_QOS)
        self._pub_clock = self._publisher(ClockMsg, '/clock', CLOCK_QOS)

        self._sub_inject = self.create_subscription(String, '~/inject', self._on_inject,
                                                    INPUT_QOS)
        self._sub_cloud = self.create_subscription(PointCloud2, '~/inject_cloud',
                                                   self._on_inject_cloud, INPUT_QOS)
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
        meta = {'particle_sim.parameters': {
            name: value if isinstance(value, str) else json.dumps(value)
            for name, value in params.items()}}
        if params['record.mcap'] and params['record.bag']:
            raise ParameterError('record.bag', 'record.mcap is set too: record one of them')
        if params['record.mcap']:
            from ..recording.mcap_writer import McapRecorder

            mcap = McapRecorder(params['record.mcap'], compression=MCAP_COMPRESSION,
                                metadata=meta)
        if params['record.bag']:
            from ..recording.bag_writer import BagRecorder

            mcap = BagRecorder(params['record.bag'], max_bag_size=params['record.max_bag_size'],
                               max_bag_duration=params['record.max_bag_duration'],
                               max_disk=params['record.max_disk'],
                               disk_policy=params['record.disk_policy'],
                               compression=MCAP_COMPRESSION, metadata=meta)
        if params['record.rrd'] or params['record.web_port']:
            from ..recording.rerun_recorder import RerunRecorder, web_viewer_url

            sc = self.sim.scenario
            port = params['record.web_port']
            rrd = RerunRecorder(params['record.rrd'], chamber_radius=sc.radius,
                                chamber_length=sc.length, kind=sc.kind, serve_web=port)
            if port:
                self.get_logger().info(
                    f'Rerun web viewer: open {web_viewer_url(port)} (or the native viewer: '
                    f'rerun rerun+http://127.0.0.1:{port + 1}/proxy)')
        return mcap, rrd

    def _record_topic(self, topic: str, type_name: str, *qos: QoSProfile) -> None:
        """Register a recorded topic with the QoS of every publisher the node has on it."""
        if self._mcap is None:
            return
        from ..recording.mcap_writer import qos_profile_yaml

        self._mcap.add_topic(topic, type_name, '\n'.join(qos_profile_yaml(
            depth=q.depth,
            history='keep_all' if q.history == HistoryPolicy.KEEP_ALL else 'keep_last',
            durability='transient_local'
            if q.durability == DurabilityPolicy.TRANSIENT_LOCAL else 'volatile') for q in qos))

    def _publisher(self, msg_type, topic: str, *qos: QoSProfile):
        """Publishers on `topic`, one per QoS profile, recorded under all of them."""
        pubs = [self.create_publisher(msg_type, topic, q) for q in qos]
        module = msg_type.__module__.split('.')[0]
        self._record_topic(pubs[0].topic_name, f'{module}/msg/{msg_type.__name__}', *qos)
        return pubs[0] if len(pubs) == 1 else pubs

    def close_recorders(self) -> None:
        """Finish the MCAP and the .rrd (idempotent); a failed MCAP is reported, not raised."""
        for recorder in (self._mcap, self._rrd):
            if recorder is not None:
                try:
                    recorder.close()
                except RecordingError as exc:
                    self.get_logger().error(f'recording failed: {exc}')

    def _recording_failed(self, exc: RecordingError) -> None:
        """Stop recording after an I/O error; the file stays readable to its last chunk."""
        self._recording_error = str(exc)
        self.get_logger().error(f'{exc}; recording stopped, the simulation goes on')
        self._mcap = None
        self._event({'type': 'recording_failed', 'reason': str(exc), 't': self.sim.t})

    # -- output ---------------------------------------------------------------------------------

    def _send(self, pub, data: bytes, record: bool = True, latched: bool = False) -> None:
        """Publish CDR bytes and (if `record`) record the same bytes; `latched` ones are
        repeated at the head of every bag split."""
        pub.publish(data)
        if record:
            self._record(pub.topic_name, data, latched)

    def _record(self, topic: str, data: bytes, latched: bool = False) -> None:
        if self._mcap is not None:
            try:
                self._mcap.write(topic, data, time.time_ns(), latched=latched)
            except RecordingError as exc:
                self._recording_failed(exc)

    def _report_bag_notices(self) -> None:
        """Splits the disk budget deleted, or a stop, as events and in the log."""
        notices = getattr(self._mcap, 'notices', None)
        while notices:
            notice = {**notices.pop(0), 't': self.sim.t}
            self.get_logger().warning(f'bag: {notice}')
            if notice['type'] == 'recording_stopped':
                self._recording_error = f'stopped: {notice["reason"]}'
            self._event(notice)

    def _record_input(self, sub, msg) -> None:
        if self._mcap is not None:
            self._record(sub.topic_name, serialize_message(msg))

    def _event(self, event: dict[str, Any]) -> None:
        try:
            text = json.dumps(event, allow_nan=False)
        except ValueError:  # a non-finite value (an `invalid` particle): null, valid JSON
            text = json.dumps({k: None if isinstance(v, float) and not math.isfinite(v) else v
                               for k, v in event.items()})
        self._send(self._pub_events, _string_bytes(text))

    def _reject(self, source: str, field: str, reason: str, label: str = '') -> None:
        self.counts['rejected'] += 1
        key = f'rejected.{source}.{field or "request"}'
        if key not in self._rejections and len(self._rejections) >= MAX_REJECTION_KEYS:
            key = f'rejected.{source}.other'
        self._rejections[key] += 1
        self._warn(source, f'{source}: rejected ({field or "request"}: {reason})')
        self._event({'type': 'rejected', 'source': source, 'field': field, 'reason': reason,
                     'label': label, 't': self.sim.t})

    def _warn(self, source: str, text: str) -> None:
        """A warning, at most LOG_BURST lines per source and second; the lines held back are
        counted in one line when the next second starts (the events and /diagnostics have
        them all)."""
        now = time.monotonic()
        window = self._log_window.setdefault(source, [now, 0, 0])
        if now - window[0] >= 1.0:
            if window[2]:
                self.get_logger().warning(f'{source}: {window[2]} more warnings in '
                                          f'{now - window[0]:.1f} s not logged (flood)')
            window[:] = [now, 0, 0]
        if window[1] < LOG_BURST:
            window[1] += 1
            self.get_logger().warning(text)
        else:
            window[2] += 1

    def _publish_chamber(self) -> None:
        sc = self.sim.scenario
        specs = messages.chamber_outline(sc.radius, sc.length)
        self._send(self._pub_chamber, messages.marker_array(specs, _ns(self.sim.t),
                                                            self.frame_id), latched=True)

    def _publish_markers(self, stamp: int) -> None:
        ps = self.sim.particles
        radius = self.sim.scenario.radius
        cap = self._param('markers.max_particles')
        while self._fates and time.monotonic() - self._fates[0][0] > FATE_MARKER_S:
            self._fates.popleft()
        ended = [f[1] for f in self._fates] or [np.zeros((0, 3))]
        ended_d = [f[2] for f in self._fates] or [np.zeros(0)]
        specs = [messages.sphere_list('particles', ps.state[:3, :ps.n].T, ps.diameter[:ps.n],
                                      cap, radius),
                 messages.sphere_list('wall_impacts', self._impacts, self._impact_diameters,
                                      cap, radius),
                 messages.sphere_list('fates', np.concatenate(ended), np.concatenate(ended_d),
                                      cap, radius)]
        if self._param('trail_length') > 1:
            specs.append(self._trails.marker(radius))
        self._send(self._pub_markers, messages.marker_array(specs, stamp, self.frame_id))
        if self._rrd is not None and self._param('trail_length') > 1:
            self._rrd.log_trails(self.sim.t, self._trails.strips(self._rrd.max_trails))

    def _publish_diagnostics(self, stamp: int) -> None:
        ticks = np.array(self._tick_ms) if self._tick_ms else np.zeros(1)
        p50, p99 = np.percentile(ticks, [50, 99])
        steps = np.array(self._tick_steps) if self._tick_steps else np.zeros((1, 2))
        intervals = np.array(self._tick_interval_ms) if self._tick_interval_ms else np.zeros(1)
        achieved = self._achieved_rtf()
        period_ms = 1e3 / self._rate()
        requested = self._param('real_time_factor')
        c = self.counts
        shedding = c['dropped'] > self._dropped_reported
        self._dropped_reported = c['dropped']
        behind = not self.paused and (p99 > period_ms or achieved < 0.9 * requested)
        problems = [text for bad, text in ((behind, 'falling behind real time'),
                                           (shedding, 'overloaded: shedding requests'),
                                           (bool(self._recording_error), 'recording ' + (
                                               'stopped' if self._recording_error.startswith(
                                                   'stopped') else 'failed')))
                    if bad]
        values = {
            'live_particles': self.sim.particles.n, 'sim_time_s': f'{self.sim.t:.6f}',
            'tick_ms_p50': f'{p50:.3f}', 'tick_ms_p99': f'{p99:.3f}',
            'tick_interval_ms_p99': f'{np.percentile(intervals, 99):.3f}',
            'tick_interval_ms_max': f'{intervals.max():.3f}',
            'tick_period_ms': f'{period_ms:.3f}', 'real_time_factor': requested,
            'real_time_factor_achieved': f'{achieved:.4g}', 'paused': self.paused,
            'steps_per_tick': f'{steps[:, 0].mean():.1f}',
            'rejected_steps_per_tick': f'{steps[:, 1].mean():.1f}',
            'steps_total': self.sim.accepted_steps,
            'rejected_steps_total': self.sim.rejected_steps,
            'injected': c['injected'], 'requests_received': c['received'],
            'requests_injected': c['injected_requests'], 'rejected_requests': c['rejected'],
            'dropped_requests': c['dropped'], 'queued_requests': len(self._queue),
            'max_queued_requests': MAX_QUEUED_REQUESTS, 'shedding': shedding,
            'wall_impacts': c['wall_impact'], 'headwall': c['headwall'], 'exits': c['exit'],
            'invalid': c['invalid'],
            'recording': self._recording_error or ('on' if self._mcap is not None else 'off'),
            **({'bag_splits': len(self._mcap.splits),
                'bag_deleted_splits': self._mcap.deleted_splits}
               if hasattr(self._mcap, 'splits') else {}),
            **dict(sorted(self._rejections.items())),
        }
        status = DiagnosticStatus(
            level=DiagnosticStatus.WARN if problems else DiagnosticStatus.OK,
            name='particle_sim: simulation', hardware_id='particle_sim',
            message='; '.join(problems) or 'ok',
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
        for kind, name in ((WALL, 'wall_impact'), (HEADWALL, 'headwall'), (EXIT, 'exit'),
                           (INVALID, 'invalid')):
            self.counts[name] += batch.count(kind)
        if batch.count(INVALID):
            self.get_logger().warning(f'{batch.count(INVALID)} particle(s) removed: non-finite '
                                      'state (invalid event)', throttle_duration_sec=1.0)
        ended = batch.kind != INVALID
        if ended.any():
            self._fates.append((time.monotonic(), batch.state[ended, :3], batch.diameter[ended]))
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
        if self._last_tick:
            self._tick_interval_ms.append(1e3 * (start - self._last_tick))
        self._last_tick = start
        self._apply_requests(start + REQUEST_BUDGET / self._rate())
        if not self.paused:
            self._advance()
        sim, ps = self.sim, self.sim.particles
        stamp = _ns(sim.t)
        clock = ClockMsg()
        clock.clock.sec, clock.clock.nanosec = divmod(stamp, 1_000_000_000)
        self._send(self._pub_clock, serialize_message(clock))
        wall = time.monotonic()
        record_cloud = self._cloud_thinner.keep(wall, self._param('record.cloud_rate'))
        self._send(self._pub_particles, messages.particle_cloud(
            ps.state, ps.diameter, ps.ids[:ps.n], stamp, self.frame_id), record_cloud)
        self._trails.update(ps.ids[:ps.n], ps.state[:3, :ps.n])
        if self._rrd is not None and record_cloud:
            self._record_rrd()
        self._report_bag_notices()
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

    def _advance(self) -> None:
        """Advance the engine by real_time_factor / publish_rate over 2^k: k grows by one after
        an advance that took more than ENGINE_BUDGET of the tick period (unless its particles
        took fewer than MIN_STEPS_TO_DIVIDE steps each: then the tick overruns and rcl skips
        periods) and shrinks by one after one that took less than a third of it, so the tick
        stays bounded and the achieved real-time factor in /diagnostics falls instead. (Powers
        of two, so a re-simulation recovers the exact step from the recorded stamps.)"""
        sim = self.sim
        dt = self._param('real_time_factor') / self._rate() / 2**self._tick_division
        steps, live = (sim.accepted_steps, sim.rejected_steps), sim.particles.n
        start = time.perf_counter()
        batch = sim.advance(dt)
        used = (time.perf_counter() - start) * self._rate()  # fraction of the period
        taken = sim.accepted_steps + sim.rejected_steps - sum(steps)
        if (used > ENGINE_BUDGET and self._tick_division < MAX_TICK_DIVISION
                and taken > MIN_STEPS_TO_DIVIDE * live):
            self._tick_division += 1
        elif used < ENGINE_BUDGET / 3 and self._tick_division > 0:
            self._tick_division -= 1
        self._tick_steps.append((sim.accepted_steps - steps[0], sim.rejected_steps - steps[1]))
        self._publish_events(batch)

    def _record_rrd(self) -> None:
        ps, t = self.sim.particles, self.sim.t
        self._rrd.log_particles(t, ps.positions, ps.diameter[:ps.n], ps.ids[:ps.n])
        seen = self.counts['injected']
        impacts = self.counts['wall_impact']
        self._rrd.log_scalars(t, ps.n, impacts, 1.0 - impacts / seen if seen else 1.0)

    def _apply_requests(self, deadline: float) -> None:
        """Apply queued requests until the queue is empty or `deadline` (perf_counter s) has
        passed; the rest wait for the next tick."""
        while self._queue and time.perf_counter() < deadline:
            source, label, payload = self._queue.popleft()
            try:
                if source == 'inject':
                    ids = self.sim.inject(payload)
                else:
                    ids = self.sim.add_particles(*payload, label=label)
            except CapacityError as exc:
                self._reject(source, exc.field, str(exc), label)
                continue
            self.counts['injected'] += len(ids)
            self.counts['injected_requests'] += 1
            event = {'type': 'injected', 'source': source, 'label': label, 'count': len(ids),
                     'first_id': int(ids[0]), 'last_id': int(ids[-1]), 't': self.sim.t}
            if source == 'inject':  # the request as applied, for re-simulation from a bag
                event['request'] = request_to_dict(payload)
            self._event(event)

    def _admit(self, source: str) -> bool:
        """Count a received request; False (dropped, counted) if the queue is full."""
        self.counts['received'] += 1
        if len(self._queue) < MAX_QUEUED_REQUESTS:
            return True
        self.counts['dropped'] += 1
        self._warn(source, f'{source}: request dropped, {MAX_QUEUED_REQUESTS} queued '
                   f'({self.counts["dropped"]} dropped in all)')
        return False

    # -- inputs ---------------------------------------------------------------------------------

    def _on_inject(self, msg: String) -> None:
        self._record_input(self._sub_inject, msg)
        if not self._admit('inject'):
            return
        try:
            request = parse_request(msg.data, self.sim.request_defaults())
        except RequestError as exc:
            self._reject('inject', exc.field, exc.reason)
            return
        self.get_logger().debug(f'inject: {request_to_dict(request)}')
        self._queue.append(('inject', request.label, request))

    def _default_density(self) -> float:
        sc = self.sim.scenario
        return sc.particle_density(sc['particle.density_ratio'])

    def _on_inject_cloud(self, msg: PointCloud2) -> None:
        self._record_input(self._sub_cloud, msg)
        if not self._admit('inject_cloud'):
            return
        sc = self.sim.scenario
        try:
            b = messages.cloud_batch(msg, self.frame_id, sc.radius, sc.length,
                                     self._param('max_request_count'),
                                     sc['particle.diameter'], self._default_density())
        except messages.CloudError as exc:
            self._reject('inject_cloud', exc.field, exc.reason)
            return
        self._queue.append(('inject_cloud', 'inject_cloud',
                            (b.positions, b.velocities, b.diameters, b.densities)))

    def _on_clicked_point(self, msg: PointStamped) -> None:
        self._record_input(self._sub_clicked, msg)
        if not self._admit('clicked_point'):
            return
        if msg.header.frame_id != self.frame_id:
            self._reject('clicked_point', 'header.frame_id',
                         f'{msg.header.frame_id!r} is not {self.frame_id!r}')
            return
        p = msg.point
        sc = self.sim.scenario
        outside = messages.outside_chamber(np.array([p.x]), np.array([p.y]), np.array([p.z]),
                                           sc.radius, sc.length)
        if outside:
            self._reject('clicked_point', 'point', outside[1])
            return
        self._queue.append(('clicked_point', 'clicked_point', (
            np.array([[p.x, p.y, p.z]]), None, np.array([sc['particle.diameter']]),
            np.array([self._default_density()]))))

    # -- services -------------------------------------------------------------------------------

    def _forget_particles(self) -> None:
        self._impacts = np.zeros((0, 3))
        self._impact_diameters = np.zeros(0)
        self._fates.clear()
        self._trails = messages.Trails(self._param('trail_length'))
        self._progress.clear()
        self._publish_chamber()

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response):
        self._event({'type': 'reset', 't': self.sim.t})
        self.sim.reset()
        self.counts.update(dict.fromkeys(self.counts, 0))
        self._rejections.clear()
        self._dropped_reported = 0
        self._forget_particles()
        response.success, response.message = True, 'reset: no particles, simulation time 0'
        return response

    def _on_clear(self, request: Trigger.Request, response: Trigger.Response):
        self._event({'type': 'clear', 't': self.sim.t})
        self.sim.clear()
        self._forget_particles()
        response.success = True
        response.message = f'cleared at simulation time {self.sim.t:.6f} s'
        return response

    def _on_pause(self, request: SetBool.Request, response: SetBool.Response):
        self.paused = bool(request.data)
        self._event({'type': 'pause', 't': self.sim.t, 'paused': self.paused})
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
        self._event({'type': 'parameters', 't': self.sim.t, 'changes': changes})
        if 'publish_rate' in changes:
            self.destroy_timer(self._timer)
            self._timer = self._create_tick_timer()
        if 'trail_length' in changes:
            self._trails = messages.Trails(changes['trail_length'])
        if 'real_time_factor' in changes or 'publish_rate' in changes:
            self._progress.clear()
        self.get_logger().info(f'parameters changed: {changes}')


def _announce_compile(estimate_s: float) -> None:
    rclpy.logging.get_logger('particle_sim').info(
        f'compiling the tracer, first start only, ~{estimate_s:.0f} s (`make setup` or '
        '`particle-sim warm-up` compiles it ahead)')


def main(args: list[str] | None = None, startup: StartUp | None = None) -> None:
    """`ros2 run particle_sim particle_sim_node`: spin until Ctrl-C or SIGTERM, then close.

    rclpy's default signal handlers turn SIGINT and SIGTERM into a context shutdown, which ends
    `spin` with ExternalShutdownException, or with an error from the callback that was running
    (its publish fails on the shut-down context); the recorders are closed either way.
    rclpy's handler also calls the Python handler it replaced: Python's default for SIGINT
    raises KeyboardInterrupt at whatever line runs, e.g. between publishing an event and
    recording it (the bag would lack a message a subscriber saw), so once the node spins that
    handler does nothing and the shutdown arrives only through rclpy, at a call into it. Until
    the tracer is compiled (or loaded from numba's cache: `engine.warm_up`, before the node and
    its recorders exist) it ends the process (`StartUp`, installed by `node_start.main` before
    the imports): a compiling tracer makes no call into rclpy for a minute. A compilation is
    announced before it starts.
    """
    from ..engine.warm_up import warm_up
    from ..kernel_cache import compile_notice

    if startup is None:
        startup = StartUp()
        startup.install()
    node = None
    try:
        rclpy.init(args=args)
        with compile_notice(_announce_compile):
            warm_up()
        startup.started()
        node = ParticleSimNode()
        rclpy.spin(node)
    except ExternalShutdownException:
        pass
    except ParameterError as exc:
        rclpy.logging.get_logger('particle_sim').fatal(f'bad parameter {exc}')
        raise SystemExit(2) from None
    except RecordingError as exc:
        rclpy.logging.get_logger('particle_sim').fatal(f'cannot record: {exc}')
        raise SystemExit(2) from None
    except Exception:
        # A signal shuts the context down under a running callback (or the node's
        # construction), whose next call into rclpy then raises (RCLError: context is
        # invalid): that is the ordinary end, not a failure.
        if rclpy.ok():
            raise
    finally:
        startup.started()
        if node is not None:
            node.close_recorders()
            node.destroy_node()
        rclpy.try_shutdown()

"""The `particle_sim` node: the engine on a wall-clock timer, injection in, particles out.

This module only wires ROS: parameters (`parameters`), publishers and subscriptions with the
QoS of `qos`, services, the tick timer and start-up. What happens in between is plain classes,
tested without a ROS graph: request intake and load shedding (`intake.RequestIntake`), tick
pacing (`pacing.TickPacer`), /diagnostics (`health`), the markers (`marker_board.MarkerBoard`)
and the recordings and event stream (`recording.session.RecordingSession`).

Each tick (`publish_rate`, steady wall clock): apply the injection requests queued since the
last tick (for at most `REQUEST_BUDGET` of the period), advance the engine (unless paused; see
`pacing`), publish /clock, `~/particles` and `~/events`, and at their own rates `~/markers`
(`markers.rate`, kept on average) and /diagnostics (1 Hz). A tick that overruns its period is
not queued: rcl skips the missed periods, and the achieved real-time factor in /diagnostics
shows it. Header stamps are simulation time. The latched outline is on `~/chamber`; where
`tf2_msgs` is installed, /tf_static carries `parent_frame` -> `frame_id` (identity).

Hostile input (SPEC §4): every input is validated in its callback; a refusal is a `rejected`
event naming the field, a warning and a count in /diagnostics; a flood is shed (`intake`).
A particle whose state becomes non-finite is removed by the engine with an `invalid` event.

Control events: besides the particle and request events, `~/events` announces what changes the
run from outside, at the simulation time it takes effect: `parameters` (the accepted changes),
`reset`, `clear` and `pause`. With the `injected` events (source, label, ids, simulation time of
application) they make a recorded bag re-simulable (`particle-sim replay --resimulate`).

Recording (`record.*`, `recording.session`): every published message is recorded as the bytes
that were published, with the wall clock as log time, and every injection input as received.
Closed on shutdown (SIGINT, SIGTERM). A recording that cannot be opened stops the node at start
(exit status 2, "cannot record: ..." in the log); one that fails while running (disk full) is
reported (error log, a `recording_failed` event, `recording` in /diagnostics) and stopped, while
the simulation goes on.
"""

from __future__ import annotations

import sys
import time
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import MarkerArray

from ..engine.simulation import Simulation
from ..engine.stepper import INVALID
from ..physics.parameters import ParameterError, scenario
from ..recording.mcap_writer import RecordingError
from ..recording.session import RecordingSession
from ..recording.thinning import FrameThinner
from . import messages, qos
from .health import DIAGNOSTICS_PERIOD, health
from .intake import RequestIntake
from .marker_board import MarkerBoard
from .node_start import StartUp
from .pacing import TickPacer
from .parameters import check_changes, declare_parameters, usage

# The recorder compresses each chunk in the tick; at 100k particles (3.2 MB a frame, 30 Hz) zstd
# takes the 99th-percentile tick past the period, lz4 does not (bench/node.py).
MCAP_COMPRESSION = 'lz4'


# key: (type, topic, QoS); the session sends and records under the key
PUBLISHED = {'particles': (PointCloud2, '~/particles', qos.CLOUD_QOS),
             'markers': (MarkerArray, '~/markers', qos.MARKER_QOS),
             'chamber': (MarkerArray, '~/chamber', qos.LATCHED_QOS),
             'events': (String, '~/events', qos.EVENT_QOS),
             'diagnostics': (DiagnosticArray, '/diagnostics', qos.DIAGNOSTICS_QOS),
             'clock': (ClockMsg, '/clock', qos.CLOCK_QOS)}
# key: (type, topic, callback method, QoS); inputs are recorded as received
SUBSCRIBED = {'inject': (String, '~/inject', '_on_inject', qos.INPUT_QOS),
              'inject_cloud': (PointCloud2, '~/inject_cloud', '_on_inject_cloud',
                               qos.INPUT_QOS),
              'clicked_point': (PointStamped, '/clicked_point', '_on_clicked_point',
                                qos.INPUT_QOS)}


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def _type_name(msg_type) -> str:
    return f'{msg_type.__module__.split(".")[0]}/msg/{msg_type.__name__}'


class ParticleSimNode(Node):
    """Holds a Simulation and serves it on ROS topics and services (SPEC §4)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('particle_sim', **kwargs)
        params = declare_parameters(self)
        self.sim = Simulation(scenario(params))
        self.sim.warm_up()  # compile the tracer now, before services are up, not in a tick
        self.frame_id = params['frame_id']
        self.paused = False
        sc = self.sim.scenario
        self._pubs = {key: self.create_publisher(msg_type, topic, profile)
                      for key, (msg_type, topic, profile) in PUBLISHED.items()}
        self._subs = {key: self.create_subscription(msg_type, topic, getattr(self, callback),
                                                    profile)
                      for key, (msg_type, topic, callback, profile) in SUBSCRIBED.items()}
        self._tf_static = self._tf_static_message(params['parent_frame'])
        self.pacer = TickPacer(self.sim)
        self.session = RecordingSession(
            params, radius=sc.radius, length=sc.length, kind=sc.kind, clock_ns=time.time_ns,
            topics={key: pub.topic_name for key, pub in self._pubs.items()}
            | {key: sub.topic_name for key, sub in self._subs.items()},
            publish=self._publish, compression=MCAP_COMPRESSION,
            warn=self.get_logger().warning, info=self.get_logger().info,
            writer_gate=self.pacer.engine_idle)
        for key, (msg_type, _, profile) in PUBLISHED.items():
            self.session.add_topic(self._pubs[key].topic_name, _type_name(msg_type),
                                   qos.qos_yaml(profile))
        for key, (msg_type, _, _, profile) in SUBSCRIBED.items():
            self.session.add_topic(self._subs[key].topic_name, _type_name(msg_type),
                                   qos.qos_yaml(profile))
        self.intake = RequestIntake(self.sim, self.session, self.get_logger().warning)
        self.board = MarkerBoard(sc.radius, self.frame_id, params['trail_length'])
        self._markers_due, self._diagnostics_due = FrameThinner(), FrameThinner()

        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(Trigger, '~/clear', self._on_clear)
        self.create_service(SetBool, '~/pause', self._on_pause)

        self._wall_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self._timer = self._create_tick_timer()
        self._pending: dict[str, Any] = {}  # changes validated by the on-set callback
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._on_parameters_set)
        self._publish_chamber()
        if self._tf_static is not None:
            self.session.add_topic(self._pubs['tf_static'].topic_name, 'tf2_msgs/msg/TFMessage',
                                   qos.qos_yaml(qos.LATCHED_QOS))
            self.session.send('tf_static', serialize_message(self._tf_static), latched=True)
        self.get_logger().info(
            f'{sc.kind} chamber a = {sc.radius} m, L/a = {sc.length_ratio}, rho_f = '
            f'{sc.gas_density:.4g} kg/m^3 ({sc.gas_density_source}); {self.pacer.rate} Hz, '
            f'real-time factor {sc["real_time_factor"]}')

    # -- set-up ---------------------------------------------------------------------------------

    def _create_tick_timer(self):
        return self.create_timer(1.0 / self.pacer.rate, self._on_tick, clock=self._wall_clock)

    def _tf_static_message(self, parent_frame: str) -> Any:
        """The /tf_static publisher's message, or None without tf2_msgs (the PyPI wheels have
        none; every ROS 2 installation has it): then there is no /tf_static publisher."""
        try:
            from tf2_msgs.msg import TFMessage
        except ImportError:
            self.get_logger().info('tf2_msgs is not installed: no /tf_static '
                                   f'{parent_frame} -> {self.frame_id}')
            return None
        self._pubs['tf_static'] = self.create_publisher(TFMessage, '/tf_static',
                                                        qos.LATCHED_QOS)
        return TFMessage(transforms=[messages.static_transform(parent_frame, self.frame_id)])

    def _publish(self, key: str, data: bytes) -> None:
        self._pubs[key].publish(data)

    def close_recorders(self) -> None:
        """Finish the recordings (idempotent); a failed one is reported, not raised. An
        advance still in flight is waited for and left out (its events would come with the
        next tick's frame, which there is not)."""
        self.pacer.close()
        self.session.close()

    # -- output ---------------------------------------------------------------------------------

    def _publish_chamber(self) -> None:
        sc = self.sim.scenario
        specs = messages.chamber_outline(sc.radius, sc.length)
        self.session.send('chamber', messages.marker_array(
            specs, _ns(self.sim.t), self.frame_id), latched=True)

    def _publish_diagnostics(self, stamp: int) -> None:
        ok, message, values = health(self.pacer, self.intake, self.session.status(),
                                     self.paused)
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK if ok else DiagnosticStatus.WARN,
            name='particle_sim: simulation', hardware_id='particle_sim', message=message,
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        self.session.send('diagnostics', serialize_message(msg))

    def _settle(self) -> None:
        """Wait for the advance in flight (`pacing`: the engine advances between ticks) and
        record its events; the simulation is then the node's to change."""
        batch = self.pacer.collect()
        if batch is None:
            return
        sim = self.sim
        if batch.count(INVALID):
            self.get_logger().warning(f'{batch.count(INVALID)} particle(s) removed: '
                                      'non-finite state (invalid event)',
                                      throttle_duration_sec=1.0)
        self.board.events(batch, max(sim.scenario['markers.max_particles'], 1))
        self.session.particle_events(sim.t, batch.to_dicts())

    def _on_tick(self) -> None:
        self.pacer.start()
        self._settle()
        self.intake.apply(self.pacer.request_deadline())
        sim, ps, sc = self.sim, self.sim.particles, self.sim.scenario
        stamp = _ns(sim.t)
        self.session.frame(sim.t, ps.state[:, :ps.n], ps.diameter[:ps.n], ps.ids[:ps.n])
        self.board.frame(ps)
        wall = time.monotonic()
        if self._markers_due.keep(wall, sc['markers.rate']):
            hot_spots = sim.hot_spots.surface_cells('energy')
            self.session.send('markers', self.board.markers(
                ps, sc['markers.max_particles'], stamp, hot_spots))
            self.session.hot_spots(sim.t, *hot_spots)
        if self._diagnostics_due.keep(wall, 1.0 / DIAGNOSTICS_PERIOD):
            self._publish_diagnostics(stamp)
        self.pacer.end(wall)
        if not self.paused:
            self.pacer.begin()
        else:
            self.pacer.idle()

    # -- inputs ---------------------------------------------------------------------------------

    def _on_inject(self, msg: String) -> None:
        self.session.record('inject', serialize_message(msg))
        self.intake.request(msg.data)

    def _on_inject_cloud(self, msg: PointCloud2) -> None:
        self.session.record('inject_cloud', serialize_message(msg))
        self.intake.cloud(msg, self.frame_id)

    def _on_clicked_point(self, msg: PointStamped) -> None:
        self.session.record('clicked_point', serialize_message(msg))
        p = msg.point
        self.intake.point(msg.header.frame_id, self.frame_id, p.x, p.y, p.z)

    # -- services -------------------------------------------------------------------------------

    def _forget_particles(self) -> None:
        self.board.clear(self.sim.scenario['trail_length'])
        self.pacer.forget_progress()
        self._publish_chamber()

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response):
        self._settle()
        self.session.event({'type': 'reset', 't': self.sim.t})
        self.sim.reset()
        self.intake.reset()
        self.session.reset()
        self._forget_particles()
        response.success, response.message = True, 'reset: no particles, simulation time 0'
        return response

    def _on_clear(self, request: Trigger.Request, response: Trigger.Response):
        self._settle()
        self.session.event({'type': 'clear', 't': self.sim.t})
        self.sim.clear()
        self._forget_particles()
        response.success = True
        response.message = f'cleared at simulation time {self.sim.t:.6f} s'
        return response

    def _on_pause(self, request: SetBool.Request, response: SetBool.Response):
        self._settle()
        self.paused = bool(request.data)
        self.session.event({'type': 'pause', 't': self.sim.t, 'paused': self.paused})
        self.pacer.forget_progress()
        response.success, response.message = True, 'paused' if self.paused else 'running'
        return response

    # -- parameters -----------------------------------------------------------------------------

    def _on_set_parameters(self, parameters) -> SetParametersResult:
        """Validate (once: `check_changes`); the post-set callback applies what passed."""
        try:
            self._pending = check_changes(parameters, self.sim.scenario.params)
        except ParameterError as exc:
            self._pending = {}
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _on_parameters_set(self, parameters) -> None:
        changes, self._pending = self._pending, {}
        if not changes:
            return
        self._settle()
        self.sim.update(changes)
        self.session.update(changes)
        self.session.event({'type': 'parameters', 't': self.sim.t, 'changes': changes})
        if 'publish_rate' in changes:
            self.destroy_timer(self._timer)
            self._timer = self._create_tick_timer()
        if 'trail_length' in changes:
            self.board.clear(changes['trail_length'])
        if 'real_time_factor' in changes or 'publish_rate' in changes:
            self.pacer.forget_progress()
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
    `-h`/`--help` before any `--ros-args` prints the usage and the parameters instead.
    """
    from ..engine.warm_up import warm_up
    from ..kernel_cache import compile_notice

    argv = sys.argv if args is None else args
    if {'-h', '--help'} & set(argv[1:argv.index('--ros-args')] if '--ros-args' in argv
                              else argv[1:]):
        print(usage())
        return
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

"""The test's side of a ROS graph with the colcon-installed node: starting and stopping the node
process, a client node (publishers, subscriptions, service clients), and input messages."""

from __future__ import annotations

import json
import signal
import subprocess
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import rclpy
from conftest import install_env
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import SetParameters
from rclpy.duration import Duration
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


def node_executable(install: Path) -> Path:
    return install / 'particle_sim' / 'lib' / 'particle_sim' / 'particle_sim_node'


def installed_params(install: Path, name: str = 'bv_reference.yaml') -> Path:
    return install / 'particle_sim' / 'share' / 'particle_sim' / 'msg_configs' / name


class NodeProcess(subprocess.Popen):
    """A process whose output (stdout and stderr, text) a thread reads as it comes, into
    `lines`. A node whose pipe nobody reads blocks in its next log line once the pipe's 64 KiB
    are full: the flood test's node did, for good, on a loaded machine (its warnings outlast a
    slower flood). `communicate` waits for the end and returns all of the output."""

    def __init__(self, cmd: list[str], **popen) -> None:
        super().__init__(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         **popen)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.stdout:
            self.lines.append(line)

    def output(self) -> str:
        return ''.join(self.lines)

    def communicate(self, input=None, timeout: float | None = None) -> tuple[str, None]:
        self.wait(timeout)
        self._reader.join(timeout)
        return self.output(), None


def start_node(install: Path, env: dict[str, str], *overrides: str,
               params: str = 'bv_reference.yaml', **popen) -> NodeProcess:
    """The installed `particle_sim_node` with an installed params file and `-p` overrides
    (`name:=value`), its output collected (`NodeProcess`)."""
    cmd = [str(node_executable(install)), '--ros-args', '--params-file',
           str(installed_params(install, params))]
    for override in overrides:
        cmd += ['-p', override]
    return NodeProcess(cmd, env=install_env(install, env), **popen)


def stop_node(proc: subprocess.Popen, sig: int = signal.SIGINT, timeout: float = 60.0) -> str:
    """Send `sig` and wait; returns the node's output."""
    proc.send_signal(sig)
    out, _ = proc.communicate(timeout=timeout)
    return out


class Client:
    """The test's side of the graph: publishers, subscriptions and service clients.

    `diagnostics` holds the key/value pairs of the newest /diagnostics status of the node.
    """

    def __init__(self) -> None:
        self.node = rclpy.create_node('particle_sim_test')
        self.events: list[dict] = []
        self.cloud: PointCloud2 | None = None
        self.clock: list[tuple[float, float]] = []
        self.diagnostics: dict[str, str] = {}
        self.diagnostics_history: list[dict[str, str]] = []
        self.diagnostics_level = b'\x00'
        self.diagnostics_message = ''
        n = self.node
        n.create_subscription(String, '/particle_sim/events', self.on_event,
                              QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        n.create_subscription(PointCloud2, '/particle_sim/particles', self.on_cloud, 5)
        n.create_subscription(Clock, '/clock', self.on_clock, 10)
        n.create_subscription(DiagnosticArray, '/diagnostics', self.on_diagnostics, 10)
        self.inject = n.create_publisher(String, '/particle_sim/inject', RELIABLE)
        self.inject_cloud = n.create_publisher(PointCloud2, '/particle_sim/inject_cloud', RELIABLE)
        self.clicked = n.create_publisher(PointStamped, '/clicked_point', RELIABLE)
        self.reset = n.create_client(Trigger, '/particle_sim/reset')
        self.clear = n.create_client(Trigger, '/particle_sim/clear')
        self.pause = n.create_client(SetBool, '/particle_sim/pause')
        self.set_parameters = n.create_client(SetParameters, '/particle_sim/set_parameters')

    def on_event(self, msg: String) -> None:
        self.events.append(json.loads(msg.data))

    def on_cloud(self, msg: PointCloud2) -> None:
        self.cloud = msg

    def on_clock(self, msg: Clock) -> None:
        self.clock.append((time.monotonic(), msg.clock.sec + 1e-9 * msg.clock.nanosec))

    def on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == 'particle_sim: simulation':
                self.diagnostics = {kv.key: kv.value for kv in status.values}
                self.diagnostics_history.append(self.diagnostics)
                self.diagnostics_level = status.level
                self.diagnostics_message = status.message

    def spin_until(self, predicate, timeout: float = 30.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            rclpy.spin_once(self.node, timeout_sec=0.02)
            if predicate():
                return True
        return False

    def spin_for(self, seconds: float) -> None:
        self.spin_until(lambda: False, seconds)

    def call(self, client, request, timeout: float = 30.0):
        assert client.wait_for_service(timeout_sec=timeout)
        future = client.call_async(request)
        assert self.spin_until(future.done, timeout)
        return future.result()

    def labelled(self, label: str, types=None) -> list[dict]:
        return [e for e in self.events
                if e.get('label') == label and (types is None or e['type'] in types)]

    def of_type(self, kind: str) -> list[dict]:
        return [e for e in self.events if e['type'] == kind]

    def send(self, text: str) -> None:
        self.inject.publish(String(data=text))

    def set_paused(self, paused: bool) -> None:
        """Pause to see injected particles before they move (a tick applies requests, then
        advances), or run."""
        assert self.call(self.pause, SetBool.Request(data=paused)).success

    def sim_time(self) -> float:
        return self.clock[-1][1] if self.clock else -1.0

    def cloud_time(self) -> float:
        """The newest cloud's stamp (s), -1 without one. Its own time, not /clock's: the two
        subscriptions are taken in turn, so either may lag the other by a few ticks."""
        if self.cloud is None:
            return -1.0
        return self.cloud.header.stamp.sec + 1e-9 * self.cloud.header.stamp.nanosec

    def set_param(self, name: str, value):
        msg = Parameter(name, value=value).to_parameter_msg()
        req = SetParameters.Request(parameters=[ParameterMsg(name=msg.name, value=msg.value)])
        return self.call(self.set_parameters, req).results[0]

    def wait_for_node(self, timeout: float = 180.0) -> bool:
        """Until the node publishes clouds and listens on `~/inject` (~3 s on the quiet 2-core
        machine with the tracer compiled, as conftest makes sure; the limit is for a machine
        many times slower)."""
        return self.spin_until(
            lambda: self.cloud is not None and self.inject.get_subscription_count() > 0, timeout)


@contextmanager
def connected_client() -> Iterator[Client]:
    """rclpy up and a Client that has seen the node (its clouds and its `~/inject`)."""
    rclpy.init()
    c = Client()
    try:
        assert c.wait_for_node(), 'the node did not come up'
        yield c
    finally:
        c.node.destroy_node()
        rclpy.shutdown()


def make_cloud(points: dict[str, np.ndarray], frame: str = 'chamber') -> PointCloud2:
    """A dense little-endian float32 PointCloud2 of the given fields (height 1)."""
    names = list(points)
    dtype = np.dtype({'names': names, 'formats': ['<f4'] * len(names),
                      'offsets': [4 * i for i in range(len(names))], 'itemsize': 4 * len(names)})
    k = len(points[names[0]])
    arr = np.zeros(k, dtype)
    for name in names:
        arr[name] = points[name]
    msg = PointCloud2(height=1, width=k, point_step=dtype.itemsize, row_step=dtype.itemsize * k,
                      is_dense=True, is_bigendian=False)
    msg.header.frame_id = frame
    msg.fields = [PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1)
                  for i, n in enumerate(names)]
    msg.data = arr.tobytes()
    return msg


# -- a flood of requests from another process -----------------------------------------------------

def flood_messages(corpus: list[list[str]]) -> list[tuple[str, object]]:
    """(topic key, message) for each corpus entry [topic key, item]: `inject` with the request
    text, `inject_cloud` and `clicked_point` with a named case (see `_CLOUDS`, `_POINTS`)."""
    out = []
    for topic, item in corpus:
        if topic == 'inject':
            out.append((topic, String(data=item)))
        elif topic == 'inject_cloud':
            out.append((topic, _CLOUDS[item]()))
        else:
            frame, x, y, z = _POINTS[item]
            point = PointStamped()
            point.header.frame_id = frame
            point.point.x, point.point.y, point.point.z = x, y, z
            out.append((topic, point))
    return out


def _points(k: int = 5, **changes) -> dict[str, np.ndarray]:
    p = {'x': np.linspace(-0.03, 0.03, k), 'y': np.zeros(k), 'z': np.full(k, 0.2)}
    p.update(changes)
    return p


def _short_cloud() -> PointCloud2:
    msg = make_cloud(_points())
    msg.data = msg.data[:-4]
    return msg


def _bad_step_cloud() -> PointCloud2:
    msg = make_cloud(_points())
    msg.point_step = 8  # the z field (offset 8) no longer fits
    return msg


def _bad_row_step_cloud() -> PointCloud2:
    msg = make_cloud(_points())
    msg.row_step = 4
    return msg


_CLOUDS = {
    'valid': lambda: make_cloud(_points(diameter=np.full(5, 5e-6))),
    'short data': _short_cloud,
    'point_step': _bad_step_cloud,
    'row_step': _bad_row_step_cloud,
    'no z': lambda: make_cloud({'x': np.zeros(3), 'y': np.zeros(3)}),
    'outside': lambda: make_cloud(_points(x=np.full(5, 0.2))),
    'nan': lambda: make_cloud(_points(z=np.array([0.2, np.nan, 0.2, 0.2, 0.2]))),
    'negative diameter': lambda: make_cloud(_points(diameter=np.full(5, -1e-6))),
    'map frame': lambda: make_cloud(_points(), frame='map'),
}
_POINTS = {
    'valid': ('chamber', 0.02, 0.0, 0.2),
    'map frame': ('map', 0.02, 0.0, 0.2),
    'outside': ('chamber', 0.5, 0.0, 0.2),
    'nan': ('chamber', float('nan'), 0.0, 0.2),
}
FLOOD_TOPICS = {'inject': (String, '/particle_sim/inject'),
                'inject_cloud': (PointCloud2, '/particle_sim/inject_cloud'),
                'clicked_point': (PointStamped, '/clicked_point')}


def flood_main(corpus_file: str, rate: float, seconds: float) -> None:
    """Publish the corpus (a JSON list of [topic key, item]) round-robin at `rate` messages per
    second for `seconds`, then print a JSON summary: sent per corpus index and per topic key,
    total, achieved rate, and whether each writer's samples were all acknowledged. Run in its
    own process (`python -c`), so the test's process keeps up with the events."""
    corpus = json.loads(Path(corpus_file).read_text())
    rclpy.init()
    node = rclpy.create_node('particle_sim_flood')
    # KEEP_ALL: a sample stays in the writer until the node's reader acknowledged it, so a node
    # that is behind slows the flood (DDS flow control) instead of losing its oldest requests.
    qos = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_ALL,
                     reliability=ReliabilityPolicy.RELIABLE)
    pubs = {key: node.create_publisher(t, name, qos) for key, (t, name) in FLOOD_TOPICS.items()}
    deadline = time.monotonic() + 60.0
    while (min(p.get_subscription_count() for p in pubs.values()) == 0
           and time.monotonic() < deadline):
        time.sleep(0.05)
    messages = flood_messages(corpus)
    sent = [0] * len(messages)
    start = time.monotonic()
    i = 0
    while (now := time.monotonic()) < start + seconds:
        ahead = start + i / rate - now
        if ahead > 0:
            time.sleep(ahead)
        j = i % len(messages)
        topic, msg = messages[j]
        pubs[topic].publish(msg)
        sent[j] += 1
        i += 1
    elapsed = time.monotonic() - start
    # reliable delivery finishes before the publishers go
    acked = {key: pub.wait_for_all_acked(Duration(seconds=60)) for key, pub in pubs.items()}
    per_topic = {key: sum(n for (t, _), n in zip(messages, sent, strict=True) if t == key)
                 for key in pubs}
    print(json.dumps({'sent': sent, 'total': i, 'seconds': elapsed, 'rate': i / elapsed,
                      'acked': acked, 'per_topic': per_topic}), flush=True)
    node.destroy_node()
    rclpy.shutdown()

"""One recording session of a run, the same for the node and for `particle-sim run` (no ROS).

A session opens what the `record.*` parameters ask for: `record.mcap` (one MCAP file) or
`record.bag` (a rosbag2 directory split by `record.max_bag_size` / `record.max_bag_duration`
within `record.max_disk`; both at once are refused), and `record.rrd` / `record.web_port` (a
Rerun file, viewer stream or web viewer). It owns what both callers used to wire twice:

- the `particle_sim.parameters` metadata of the bag;
- the message stream: every message goes out through `publish` (the node's ROS publishers;
  none headless) and, unless thinned, the same CDR bytes into the bag, stamped by `clock_ns`
  (wall time for the node, simulation time headless); `record.cloud_rate` thins the recorded
  `particles` frames (bag and .rrd) on that clock, never the published ones;
- the events: the `injected` event of an applied request, the particle events of the engine
  (passed on as the engine makes them: new event types and fields reach the recordings without
  an edit here), control events from the caller; all JSON on `events`;
- the tally of injections and fates and the Rerun series drawn from it (live count, wall
  impacts, headwall contacts, the confinement fraction of `engine.confinement`), and the
  contacts drawn where they happened;
- the bag's notices (splits deleted for `record.max_disk`, a stop) as events and warnings, and
  a failure while recording (disk full): reported once, recording stopped, the run goes on.

Messages are sent and recorded by key (`particles`, `events`, `clock`, `inject`, ... ):
`topics` maps each key to its topic name (the node's resolved names; headless, `RUN_TOPICS`).
"""

from __future__ import annotations

import json
import math
import threading
from collections.abc import Callable, Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ..engine.confinement import FateTally
from ..physics.parameters import ParameterError
from .cdr import CdrWriter
from .display import Trails
from .mcap_writer import RecordingError
from .point_cloud import particle_cloud
from .thinning import FrameThinner

__all__ = ["Recorder", "RecordingSession", "event_json", "string_message"]


@runtime_checkable
class Recorder(Protocol):
    """What the session needs of a bag writer (McapRecorder, BagRecorder)."""

    notices: list[dict[str, object]]  # bag events for the caller (deleted splits, a stop)

    @property
    def failed(self) -> bool: ...

    def add_topic(self, topic: str, type_name: str, qos: str | None = None) -> int: ...

    def write(self, topic: str, data: bytes, log_time_ns: int,
              publish_time_ns: int | None = None, *, latched: bool = False) -> None: ...

    def stats(self) -> dict[str, int]: ...

    def close(self) -> None: ...


def string_message(text: str) -> bytes:
    """CDR bytes of a std_msgs/String."""
    w = CdrWriter()
    w.string(text)
    return w.bytes()


def event_json(event: Mapping[str, Any]) -> str:
    """An event as one JSON object; a non-finite number (an `invalid` particle) as null."""
    try:
        return json.dumps(event, allow_nan=False)
    except ValueError:
        return json.dumps({k: None if isinstance(v, float) and not math.isfinite(v) else v
                           for k, v in event.items()})


# The topics `particle-sim run` records, as the node names them: key -> (topic, type)
RUN_TOPICS = {'particles': ('/particle_sim/particles', 'sensor_msgs/msg/PointCloud2'),
              'events': ('/particle_sim/events', 'std_msgs/msg/String'),
              'inject': ('/particle_sim/inject', 'std_msgs/msg/String'),
              'clock': ('/clock', 'rosgraph_msgs/msg/Clock')}


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def _metadata(params: Mapping[str, Any]) -> dict[str, dict[str, str]]:
    return {'particle_sim.parameters': {name: value if isinstance(value, str) else
                                        json.dumps(value) for name, value in params.items()}}


def open_bag(params: Mapping[str, Any], compression: str,
             gate: threading.Event | None = None) -> Recorder | None:
    """The MCAP or bag recorder `record.mcap` / `record.bag` ask for, or None (`gate`: its
    writer thread's, `mcap_writer`). Raises ParameterError if both are set, RecordingError if it
    cannot be opened."""
    mcap, bag = params['record.mcap'], params['record.bag']
    if mcap and bag:
        raise ParameterError('record.bag', 'record.mcap is set too: record one of them')
    if mcap:
        from .mcap_writer import McapRecorder

        return McapRecorder(mcap, compression=compression, metadata=_metadata(params), gate=gate)
    if bag:
        from .bag_writer import BagRecorder

        return BagRecorder(bag, max_bag_size=params['record.max_bag_size'],
                           max_bag_duration=params['record.max_bag_duration'],
                           max_disk=params['record.max_disk'],
                           disk_policy=params['record.disk_policy'], compression=compression,
                           metadata=_metadata(params), gate=gate)
    return None


class RecordingSession:
    """The recordings and the event stream of one run (module docstring).

    `params`: the resolved parameters (SPEC §4 names); `radius`, `length` (m) and `kind` the
    chamber's; `clock_ns()`: log time of a recorded message (ns) and the clock of
    `record.cloud_rate`; `topics`: key -> topic name (None: those of RUN_TOPICS, registered
    here); `publish(key, data)`: sends CDR bytes (None: record only);
    `warn(text)`, `info(text)`: log lines; `writer_gate`: the bag writer's (`mcap_writer`).
    `tally` counts `injected` and the events by type.
    """

    def __init__(self, params: Mapping[str, Any], *, radius: float, length: float, kind: str,
                 clock_ns: Callable[[], int], topics: Mapping[str, str] | None = None,
                 publish: Callable[[str, bytes], None] | None = None,
                 compression: str = 'zstd', warn: Callable[[str], None] = print,
                 info: Callable[[str], None] = print,
                 writer_gate: threading.Event | None = None) -> None:
        self.params = params
        self.frame_id = params['frame_id']
        self.topics = dict(topics) if topics is not None else {
            key: topic for key, (topic, _) in RUN_TOPICS.items()}
        self.tally = FateTally()
        self.error = ''  # why recording stopped, for /diagnostics
        self._t = 0.0  # simulation time of the latest frame or events, s
        self._clock_ns = clock_ns
        self._publish = publish
        self._warn, self._info = warn, info
        self._thinner = FrameThinner()
        self.bag = open_bag(params, compression, writer_gate)
        # splits the disk budget deleted, as announced on ~/events (the writer thread deletes
        # them; /diagnostics counts what the events have said, so the two agree)
        self._deleted_reported = 0
        self.rrd = None
        if params['record.rrd'] or params['record.web_port']:
            from .rerun_recorder import RerunRecorder, web_viewer_url

            port = params['record.web_port']
            try:
                self.rrd = RerunRecorder(params['record.rrd'], chamber_radius=radius,
                                         chamber_length=length, kind=kind, serve_web=port)
            except RecordingError:
                self._close_bag()
                raise
            if port:
                info(f'Rerun web viewer: open {web_viewer_url(port)} (or the native viewer: '
                     f'rerun rerun+http://127.0.0.1:{port + 1}/proxy)')
        self._trails = Trails(params['trail_length'], self.rrd.max_trails) if self.rrd else None
        if topics is None:
            for topic, type_name in RUN_TOPICS.values():
                self.add_topic(topic, type_name)

    @property
    def recording(self) -> bool:
        return self.bag is not None or self.rrd is not None

    def add_topic(self, topic: str, type_name: str, qos: str | None = None) -> None:
        """Register a recorded topic (`qos`: its offered_qos_profiles YAML)."""
        if self.bag is not None:
            self.bag.add_topic(topic, type_name, qos)

    # -- the message stream ---------------------------------------------------------------------

    def send(self, key: str, data: bytes, *, record: bool = True,
             latched: bool = False) -> None:
        """Publish CDR bytes on the topic of `key` and (if `record`) record the same bytes;
        `latched` ones are repeated at the head of every bag split."""
        if self._publish is not None:
            self._publish(key, data)
        if record:
            self.record(key, data, latched=latched)

    def record(self, key: str, data: bytes, *, latched: bool = False) -> None:
        """Record CDR bytes only (an input as received)."""
        if self.bag is None:
            return
        try:
            self.bag.write(self.topics[key], data, self._clock_ns(), latched=latched)
        except RecordingError as exc:
            self._failed(exc)

    def event(self, event: Mapping[str, Any]) -> None:
        self.send('events', string_message(event_json(event)))

    def injected(self, source: str, label: str, ids: np.ndarray, t: float,
                 request: dict[str, Any] | None = None) -> None:
        """The `injected` event of an applied request (`request`: as applied, so that a bag
        can be re-simulated) and its count."""
        self._t = t
        self.tally['injected'] += len(ids)
        event = {'type': 'injected', 'source': source, 'label': label, 'count': len(ids),
                 'first_id': int(ids[0]), 'last_id': int(ids[-1]), 't': t}
        if request is not None:
            event['request'] = request
        self.event(event)

    def particle_events(self, t: float, events: list[dict[str, Any]]) -> None:
        """Particle events (dicts as `EventBatch.to_dicts`, any type) of an advance ending at
        t (s): counted, sent, and the contacts drawn in the .rrd."""
        self._t = t
        self.tally.update(e['type'] for e in events)
        for event in events:
            self.event(event)
        if self.rrd is None:
            return
        from .rerun_recorder import CONTACTS

        for kind in CONTACTS:
            hits = [e for e in events if e['type'] == kind]
            if hits:
                self.rrd.log_contacts(t, kind, np.array([[e['x'], e['y'], e['z']] for e in hits]),
                                      np.array([e['diameter'] for e in hits]))

    def hot_spots(self, t: float, points: np.ndarray, energy_per_area: np.ndarray) -> None:
        """The hot-spot map at t (s), into the .rrd: the wall cells hit so far, points (k, 3) m,
        impact energy per area (k,) J/m^2 (engine.hot_spots)."""
        if self.rrd is not None:
            self.rrd.log_hot_spots(t, points, energy_per_area)

    def frame(self, t: float, state: np.ndarray, diameter: np.ndarray, ids: np.ndarray) -> None:
        """The live particles at t (s): state (6, n) SI, diameter (n,) m, ids (n,), sorted.
        The cloud and /clock are published; the recorded cloud and the .rrd thinned."""
        self._t = t
        stamp = _ns(t)
        keep = self._thinner.keep(self._clock_ns() * 1e-9, self.params['record.cloud_rate'])
        self.send('clock', _clock_message(stamp))
        self.send('particles', particle_cloud(state, diameter, ids, stamp,
                                                           self.frame_id), record=keep)
        if self.rrd is not None and keep:
            positions = state[:3].T
            self.rrd.log_particles(t, positions, diameter, ids)
            self.rrd.log_scalars(t, len(ids), self.tally)
            if self._trails is not None and self._trails.length > 1:
                self._trails.update(ids, state[:3])
                self.rrd.log_trails(t, self._trails.strips(self.rrd.max_trails))
        self._report_notices(t)

    def update(self, changes: Mapping[str, Any]) -> None:
        """Parameters changed at run time (`record.cloud_rate`, `trail_length`)."""
        self.params = {**self.params, **changes}
        if 'trail_length' in changes and self._trails is not None:
            self._trails = Trails(changes['trail_length'], self._trails.capacity)

    def reset(self) -> None:
        """Forget the tally and the trails (the node's ~/reset)."""
        self.tally.clear()
        if self._trails is not None:
            self._trails = Trails(self._trails.length, self._trails.capacity)

    def status(self) -> dict[str, Any]:
        """`recording` (off, on, or why it stopped) and the bag's figures, for /diagnostics."""
        state = self.error or ('on' if self.recording else 'off')
        if self.bag is None:
            return {'recording': state}
        return {'recording': state, **self.bag.stats(),
                'bag_deleted_splits': self._deleted_reported}

    def close(self) -> None:
        """Finish the bag and the .rrd (idempotent); a failed bag is reported, not raised."""
        self._close_bag()
        if self.rrd is not None:
            self.rrd.close()

    # -- failures and notices -------------------------------------------------------------------

    def _close_bag(self) -> None:
        if self.bag is not None:
            try:
                self.bag.close()
            except RecordingError as exc:
                self._warn(f'recording failed: {exc}')

    def _failed(self, exc: RecordingError) -> None:
        """Stop recording after an I/O error; the file stays readable to its last chunk."""
        self.error = str(exc)
        self._warn(f'{exc}; recording stopped, the simulation goes on')
        self.bag = None
        self.event({'type': 'recording_failed', 'reason': str(exc), 't': self._t})

    def _report_notices(self, t: float) -> None:
        """Splits the disk budget deleted, or a stop, as events and warnings."""
        notices = self.bag.notices if self.bag is not None else []
        while notices:
            notice = {**notices.pop(0), 't': t}
            self._warn(f'bag: {notice}')
            if notice['type'] == 'recording_stopped':
                self.error = f'stopped: {notice["reason"]}'
            self._deleted_reported += notice['type'] == 'bag_split_deleted'
            self.event(notice)


def _clock_message(stamp_ns: int) -> bytes:
    """CDR bytes of a rosgraph_msgs/Clock."""
    w = CdrWriter()
    sec, nanosec = divmod(stamp_ns, 1_000_000_000)
    w.int32(sec)
    w.uint32(nanosec)
    return w.bytes()

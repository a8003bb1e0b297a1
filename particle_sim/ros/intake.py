"""Request intake of the node: validation, the bounded queue and its load shedding (no ROS).

Every input is validated when it arrives; a refusal is a `rejected` event naming the field and
the reason, a warning (throttled, `LogThrottle`) and a count (`rejected`, and per source and
field `rejected.<source>.<field>`). Valid requests wait in a queue of at most
`MAX_QUEUED_REQUESTS`; one arriving at a full queue is dropped unparsed (counted in `dropped`).
`apply` takes queued requests until a deadline and leaves the rest for the next tick, so a
flood costs requests, not the tick rate. Every request received is injected, rejected or
dropped: `received` = `injected_requests` + `rejected` + `dropped` once the queue is empty.
"""

from __future__ import annotations

import time
from collections import Counter, deque
from collections.abc import Callable
from typing import Any

import numpy as np

from ..engine.particles import CapacityError
from ..engine.request import RequestError, parse_request, request_to_dict
from ..engine.simulation import Simulation
from ..recording.session import RecordingSession
from . import messages

MAX_QUEUED_REQUESTS = 1000
MAX_REJECTION_KEYS = 64  # distinct (source, field) counters; field names come from the input
# Log lines per source and second before the rest are summarised. rclpy's logger inspects the
# caller's frame on every call (~0.3 ms, even when throttled), so a flood must not reach it.
LOG_BURST = 10
COUNTS = ('received', 'injected_requests', 'rejected', 'dropped')


class LogThrottle:
    """At most LOG_BURST warnings per source and second; the lines held back are counted in
    one line when the next second starts (the events and /diagnostics have them all)."""

    def __init__(self, warn: Callable[[str], None]) -> None:
        self._warn = warn
        self._windows: dict[str, list[float | int]] = {}  # source -> [start, lines, held]

    def warn(self, source: str, text: str) -> None:
        now = time.monotonic()
        window = self._windows.setdefault(source, [now, 0, 0])
        if now - window[0] >= 1.0:
            if window[2]:
                self._warn(f'{source}: {window[2]} more warnings in {now - window[0]:.1f} s '
                           'not logged (flood)')
            window[:] = [now, 0, 0]
        if window[1] < LOG_BURST:
            window[1] += 1
            self._warn(text)
        else:
            window[2] += 1


class RequestIntake:
    """The requests of `~/inject`, `~/inject_cloud` and `/clicked_point`, from arrival to the
    engine. `counts` holds COUNTS; `rejections` the per source and field counters."""

    def __init__(self, sim: Simulation, session: RecordingSession,
                 warn: Callable[[str], None]) -> None:
        self.sim = sim
        self.session = session
        self.log = LogThrottle(warn)
        self.counts = dict.fromkeys(COUNTS, 0)
        self.rejections: Counter[str] = Counter()
        self.queue: deque[tuple[str, str, Any]] = deque()
        self._dropped_reported = 0

    def reset(self) -> None:
        self.counts = dict.fromkeys(COUNTS, 0)
        self.rejections.clear()
        self._dropped_reported = 0

    def shedding(self) -> bool:
        """Whether requests were dropped since the last call (for /diagnostics)."""
        dropped = self.counts['dropped'] > self._dropped_reported
        self._dropped_reported = self.counts['dropped']
        return dropped

    # -- arrival --------------------------------------------------------------------------------

    def _admit(self, source: str) -> bool:
        """Count a received request; False (dropped, counted) if the queue is full."""
        self.counts['received'] += 1
        if len(self.queue) < MAX_QUEUED_REQUESTS:
            return True
        self.counts['dropped'] += 1
        self.log.warn(source, f'{source}: request dropped, {MAX_QUEUED_REQUESTS} queued '
                      f'({self.counts["dropped"]} dropped in all)')
        return False

    def reject(self, source: str, field: str, reason: str, label: str = '') -> None:
        self.counts['rejected'] += 1
        key = f'rejected.{source}.{field or "request"}'
        if key not in self.rejections and len(self.rejections) >= MAX_REJECTION_KEYS:
            key = f'rejected.{source}.other'
        self.rejections[key] += 1
        self.log.warn(source, f'{source}: rejected ({field or "request"}: {reason})')
        self.session.event({'type': 'rejected', 'source': source, 'field': field,
                            'reason': reason, 'label': label, 't': self.sim.t})

    def request(self, text: str) -> None:
        """An injection request (YAML or JSON, SPEC §4) from `~/inject`."""
        if not self._admit('inject'):
            return
        try:
            request = parse_request(text, self.sim.request_defaults())
        except RequestError as exc:
            self.reject('inject', exc.field, exc.reason)
            return
        self.queue.append(('inject', request.label, request))

    def cloud(self, msg: Any, frame_id: str) -> None:
        """A batch from `~/inject_cloud` (a sensor_msgs/PointCloud2)."""
        if not self._admit('inject_cloud'):
            return
        sc = self.sim.scenario
        try:
            b = messages.cloud_batch(msg, frame_id, sc.radius, sc.length,
                                     sc['max_request_count'], sc['particle.diameter'],
                                     self._default_density())
        except messages.CloudError as exc:
            self.reject('inject_cloud', exc.field, exc.reason)
            return
        self.queue.append(('inject_cloud', 'inject_cloud',
                           (b.positions, b.velocities, b.diameters, b.densities)))

    def point(self, frame: str, frame_id: str, x: float, y: float, z: float) -> None:
        """A click from `/clicked_point` (RViz's Publish Point) at (x, y, z) m in `frame`:
        the default particle there."""
        if not self._admit('clicked_point'):
            return
        if frame != frame_id:
            self.reject('clicked_point', 'header.frame_id', f'{frame!r} is not {frame_id!r}')
            return
        sc = self.sim.scenario
        outside = messages.outside_chamber(np.array([x]), np.array([y]), np.array([z]),
                                           sc.radius, sc.length)
        if outside:
            self.reject('clicked_point', 'point', outside[1])
            return
        self.queue.append(('clicked_point', 'clicked_point', (
            np.array([[x, y, z]]), None, np.array([sc['particle.diameter']]),
            np.array([self._default_density()]))))

    def _default_density(self) -> float:
        sc = self.sim.scenario
        return sc.particle_density(sc['particle.density_ratio'])

    # -- application ----------------------------------------------------------------------------

    def apply(self, deadline: float) -> None:
        """Apply queued requests until the queue is empty or `deadline` (perf_counter s) has
        passed; the rest wait for the next tick."""
        while self.queue and time.perf_counter() < deadline:
            source, label, payload = self.queue.popleft()
            try:
                if source == 'inject':
                    ids = self.sim.inject(payload)
                else:
                    ids = self.sim.add_particles(*payload, label=label)
            except CapacityError as exc:
                self.reject(source, exc.field, str(exc), label)
                continue
            self.counts['injected_requests'] += 1
            self.session.injected(source, label, ids, self.sim.t,
                                  request_to_dict(payload) if source == 'inject' else None)

"""Re-running a recorded run from its bag and comparing it with the recorded particles.

The bag holds what a run needs: the parameters (metadata ``particle_sim.parameters``, values as
strings or JSON) and, in the ``injected`` events on ``/particle_sim/events``, every injection
request as it was applied (normalised, with the ids it got). The engine is deterministic given
the parameters (the seed among them), the requests, the simulation times they were applied at
and the sequence of ``advance(dt)`` calls, so re-running it reproduces the recorded clouds
exactly, i.e. bit for bit after casting the engine's float64 to the cloud's float32.

Replaying in file order, each applied event at its recorded time, is what recovers the
sequence: a writer queues messages in the order it makes them, and the node and ``particle-sim
run`` both publish a request's ``injected`` event when it is applied, before the advance that
follows it. ``particle-sim run`` applies it at the time of the last stamp; the node applies it
at the start of a tick, after the advance that ran between ticks (``ros.pacing``) and before
that tick's stamps, so the re-run first advances to the event's time ``t``, as it does for the
control events below. The raw ``~/inject`` messages are the inputs as received (the node may
apply them ticks later, when a tick's request budget is spent).

The engine's result depends on ``dt`` itself, not only on the time reached, so the re-run
advances in the recorder's increments: the output interval, taken as ``real_time_factor /
publish_rate`` (the node), ``1 / publish_rate`` (``particle-sim run``) or, when neither rounds to
the recorded stamp interval, that interval itself (``run --every S``); and a last, shorter step
onto a stamp that is not a whole interval further (the end of ``run --duration``). The re-run
advances onto every ``/clock`` stamp (published every tick), so a bag whose cloud was recorded
at a lower rate (``record.cloud_rate``) is re-run tick by tick and compared at its clouds.

The node announces on ``~/events`` what changes a run from outside, and the bag holds those
events in order: ``parameters`` (accepted run-time changes: applied to the re-run, and a new
output interval if the rate or the real-time factor changed), ``reset`` and ``clear``.
Not reproducible: the ``~/inject_cloud`` and ``/clicked_point`` inputs (refused here).
No rclpy: messages are decoded with ``mcap_ros2`` from the installed definitions.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory

from ..engine.particles import CapacityError
from ..engine.request import RequestError, parse_request
from ..engine.simulation import Simulation
from ..physics.parameters import SPECS, ParameterError, check_value, scenario
from .mcap_reader import iter_messages, read_metadata
from .point_cloud import cloud_to_arrays
from .schemas import message_definition

__all__ = [
    "PARAMETERS_METADATA",
    "ResimulationError",
    "ResimulationReport",
    "parameters_from_metadata",
    "resimulate",
]

PARAMETERS_METADATA = "particle_sim.parameters"
PARTICLES_TOPIC = "/particle_sim/particles"
INJECT_TOPIC = "/particle_sim/inject"
CLOCK_TOPIC = "/clock"
EVENTS_TOPIC = "/particle_sim/events"
UNSUPPORTED_INPUTS = ("/particle_sim/inject_cloud", "/clicked_point")
# Events that change the run, applied at their recorded time `t` (s).
APPLIED_EVENTS = ("injected", "parameters", "reset", "clear")


class ResimulationError(ValueError):
    """The bag cannot be re-simulated (no parameters, bad values, inputs not replayable)."""


@dataclass
class FrameMismatch:
    """A recorded cloud the re-run does not reproduce: time (s) and what differs."""

    t: float
    reason: str


@dataclass
class ResimulationReport:
    """Outcome of :func:`resimulate`; ``max_deviation`` in m (float32 positions)."""

    frames: int = 0
    requests: int = 0
    rejected: int = 0
    points: int = 0
    max_deviation: float = 0.0
    mismatches: list[FrameMismatch] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.frames > 0 and not self.mismatches


def parameters_from_metadata(metadata: dict[str, dict[str, str]]) -> dict[str, Any]:
    """The run's parameters (dotted name -> value, each checked) from a bag's metadata."""
    record = metadata.get(PARAMETERS_METADATA)
    if not record:
        raise ResimulationError(f"no {PARAMETERS_METADATA!r} metadata record in the bag")
    params = {}
    for name, text in record.items():
        spec = SPECS.get(name)
        if spec is None:
            raise ResimulationError(f"parameter {name!r} in the bag is unknown to this version")
        try:
            value = text if isinstance(spec.default, str) else json.loads(text)
            params[name] = check_value(name, value)
        except (ValueError, ParameterError) as exc:
            raise ResimulationError(f"parameter {name} = {text!r} in the bag: {exc}") from exc
    return params


def _ns(t: float) -> int:
    return int(round(t * 1e9))


class _Decoders:
    """mcap_ros2 decoders by ROS type name, from the installed message definitions."""

    def __init__(self) -> None:
        self._factory = DecoderFactory()
        self._decoders: dict[str, Any] = {}

    def __call__(self, type_name: str, data: bytes) -> Any:
        decoder = self._decoders.get(type_name)
        if decoder is None:
            schema = Schema(id=len(self._decoders) + 1, name=type_name, encoding="ros2msg",
                            data=message_definition(type_name).encode())
            decoder = self._decoders[type_name] = self._factory.decoder_for("cdr", schema)
        return decoder(data)


class _Clock:
    """Advances a simulation onto recorded stamps in the recorder's increments."""

    def __init__(self, sim: Simulation) -> None:
        self.sim = sim
        p = sim.scenario
        self._candidates = (p["real_time_factor"] / p["publish_rate"], 1.0 / p["publish_rate"])
        self.step: float | None = None

    def _choose_step(self, interval_ns: int) -> float:
        # stamps are rounded to ns, so an interval of c s shows as round(c) +- 1 ns
        if self._slowed_tick(interval_ns) is not None:
            return self._candidates[0]
        return next((c for c in self._candidates if abs(_ns(c) - interval_ns) <= 1),
                    interval_ns / 1e9)

    def _slowed_tick(self, interval_ns: int) -> float | None:
        """The step of a node tick its engine budget cut to real_time_factor / publish_rate
        over 2^k (ros.node), if the interval is one."""
        step = self._candidates[0]
        while _ns(step) > interval_ns + 1 and step > 1e-12:
            step *= 0.5
            if abs(_ns(step) - interval_ns) <= 1:
                return step
        return None

    def advance_to(self, stamp_ns: int) -> list:
        """Advance to the stamp; returns the event batches. Raises if time went backwards."""
        sim = self.sim
        now = _ns(sim.t)
        if stamp_ns < now:
            raise ResimulationError(
                f"recorded time goes back from {now * 1e-9:.9f} s to {stamp_ns * 1e-9:.9f} s "
                "with no recorded reset")
        if stamp_ns > now and self.step is None:
            self.step = self._choose_step(stamp_ns - now)
        step = self._slowed_tick(stamp_ns - now) or self.step
        batches = []
        while _ns(sim.t) < stamp_ns:
            full = _ns(sim.t + step) <= stamp_ns
            batches.append(sim.advance(step if full else stamp_ns / 1e9 - sim.t))
        return batches


def _compare(report: ResimulationReport, sim: Simulation, cloud: dict[str, np.ndarray],
             t: float, tolerance: float) -> None:
    ps = sim.particles
    width = len(cloud["id"])
    if width != ps.n:
        report.mismatches.append(FrameMismatch(
            t, f"{width} points recorded, {ps.n} particles live in the re-run"))
        return
    ids = ps.ids[:width]
    if not np.array_equal(cloud["id"], ids):
        differ = int(np.count_nonzero(cloud["id"] != ids))
        report.mismatches.append(FrameMismatch(t, f"particle ids differ at {differ} points"))
        return
    resimulated = ps.state[:3, :width].astype(np.float32)
    recorded = np.stack([cloud["x"], cloud["y"], cloud["z"]]).astype(np.float32)
    deviation = float(np.max(np.abs(resimulated.astype(float) - recorded), initial=0.0))
    report.points += width
    report.max_deviation = max(report.max_deviation, deviation)
    if not deviation <= tolerance:  # NaN too
        report.mismatches.append(FrameMismatch(t, f"positions deviate by up to {deviation:.3g} m"))


def _inject(sim: Simulation, report: ResimulationReport, event: dict[str, Any]) -> None:
    """Apply the request of a recorded `injected` event, at the time it was applied then."""
    request = event.get("request")
    if request is None:
        raise ResimulationError(f"an injected event without its request (source "
                                f"{event.get('source')!r}): cannot be re-simulated")
    report.requests += 1
    try:
        ids = sim.inject(parse_request(json.dumps(request), sim.request_defaults()))
    except (RequestError, CapacityError) as exc:
        raise ResimulationError(f"a recorded request is refused on re-run: {exc}") from exc
    if (int(ids[0]), len(ids)) != (event.get("first_id"), event.get("count")):
        raise ResimulationError(f"request {event.get('label')!r} got ids {int(ids[0])}.. "
                                f"({len(ids)}), recorded {event.get('first_id')}.. "
                                f"({event.get('count')})")


def _apply_control(sim: Simulation, clock: _Clock, event: dict[str, Any]) -> _Clock:
    """Apply a recorded control event (parameters, reset, clear); other events change nothing.
    Returns the clock to go on with (a new one when the output interval may have changed)."""
    kind = event.get("type")
    if kind == "parameters":
        try:
            sim.update(event["changes"])
        except ParameterError as exc:
            raise ResimulationError(f"recorded parameter change refused: {exc}") from exc
        return _Clock(sim)
    if kind == "reset":
        sim.reset()
        return _Clock(sim)
    if kind == "clear":
        sim.clear()
    return clock


def resimulate(path: str | os.PathLike[str], tolerance: float = 0.0) -> ResimulationReport:
    """Re-run the engine from a bag's parameters and requests; compare with its clouds.

    ``tolerance`` (m): the largest position deviation accepted; 0 means equal at float32.
    Raises ResimulationError if the bag cannot be re-simulated.
    """
    try:
        sim = Simulation(scenario(parameters_from_metadata(read_metadata(path))))
    except ParameterError as exc:
        raise ResimulationError(f"parameters in the bag: {exc}") from exc
    clock = _Clock(sim)
    decode = _Decoders()
    report = ResimulationReport()
    topics = (PARTICLES_TOPIC, EVENTS_TOPIC, CLOCK_TOPIC, *UNSUPPORTED_INPUTS)
    for topic, type_name, _, data in iter_messages(path, topics):
        if topic in UNSUPPORTED_INPUTS:
            raise ResimulationError(f"the bag has input on {topic}: only {INJECT_TOPIC} "
                                    "requests can be re-simulated")
        msg = decode(type_name, data)
        if topic == EVENTS_TOPIC:
            event = json.loads(msg.data)
            if event.get("type") in APPLIED_EVENTS:
                clock.advance_to(_ns(event["t"]))
            if event.get("type") == "injected":
                _inject(sim, report, event)
            elif event.get("type") == "rejected":
                report.rejected += 1
            else:
                clock = _apply_control(sim, clock, event)
            continue
        stamp = msg.clock if topic == CLOCK_TOPIC else msg.header.stamp
        stamp_ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        clock.advance_to(stamp_ns)
        if topic == CLOCK_TOPIC:
            continue
        report.frames += 1
        _compare(report, sim, cloud_to_arrays(msg), stamp_ns * 1e-9, tolerance)
    if report.frames == 0:
        raise ResimulationError(f"no {PARTICLES_TOPIC} messages in the bag")
    return report

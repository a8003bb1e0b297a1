"""The node's parts that are plain classes, without a ROS graph: the recording session, request
intake and load shedding, tick pacing, /diagnostics and the markers."""

from __future__ import annotations

import json
import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray

from particle_sim.engine.events import NO_OUTCOME, EventBatch
from particle_sim.engine.simulation import Simulation
from particle_sim.engine.stepper import EXIT, WALL
from particle_sim.engine.walls import NO_GUARD, STICK
from particle_sim.physics.parameters import ParameterError, resolve, scenario
from particle_sim.recording.bag_writer import BagRecorder
from particle_sim.recording.mcap_reader import iter_messages
from particle_sim.recording.mcap_writer import McapRecorder
from particle_sim.recording.session import RUN_TOPICS, Recorder, RecordingSession
from particle_sim.ros import intake as intake_module
from particle_sim.ros.health import health
from particle_sim.ros.intake import RequestIntake
from particle_sim.ros.marker_board import MarkerBoard
from particle_sim.ros.pacing import TICK_BUDGET, TickPacer

pytestmark = pytest.mark.filterwarnings("ignore:module 'sre_:DeprecationWarning")


class Sent:
    """A stand-in publisher: what a session sends, by key."""

    def __init__(self) -> None:
        self.messages: list[tuple[str, bytes]] = []

    def __call__(self, key: str, data: bytes) -> None:
        self.messages.append((key, data))

    def events(self) -> list[dict]:
        return [json.loads(deserialize_message(d, String).data)
                for k, d in self.messages if k == 'events']


def _session(params: dict, clock=lambda: 1_000, **kw) -> tuple[RecordingSession, Sent]:
    sent = Sent()
    sc = scenario(params)
    return RecordingSession(params, radius=sc.radius, length=sc.length, kind=sc.kind,
                            clock_ns=clock, publish=sent, warn=lambda text: None, **kw), sent


def test_both_bag_writers_are_recorders(tmp_path: Path) -> None:
    with McapRecorder(tmp_path / 'a.mcap') as mcap, BagRecorder(tmp_path / 'bag') as bag:
        assert isinstance(mcap, Recorder) and isinstance(bag, Recorder)
        assert mcap.stats() == {} and set(bag.stats()) == {'bag_splits', 'bag_deleted_splits'}


def test_session_records_what_it_publishes_and_passes_any_event_through(tmp_path) -> None:
    """Events of a type or with fields the session has never heard of (a `rebound` with a
    `normal_speed`) reach the bag and the tally unchanged; the injected event is the node's."""
    params = resolve({'record.mcap': str(tmp_path / 'run.mcap')})
    session, sent = _session(params)
    session.injected('inject', 'a', np.array([4, 5, 6], np.uint32), 0.5, {'count': 3})
    future = {'type': 'rebound', 'id': 4, 't': 0.6, 'x': 0.1, 'y': 0.0, 'z': 0.2,
              'diameter': 1e-5, 'normal_speed': 3.5}
    session.particle_events(0.6, [future, {**future, 'type': 'exit', 'steps': 7},
                                  {**future, 'type': 'invalid', 'x': math.nan}])
    state = np.zeros((6, 2))
    session.frame(0.6, state, np.full(2, 1e-5), np.array([5, 6], np.uint32))
    session.close()
    events = sent.events()
    assert events[0] == {'type': 'injected', 'source': 'inject', 'label': 'a', 'count': 3,
                         'first_id': 4, 'last_id': 6, 't': 0.5, 'request': {'count': 3}}
    assert events[1] == future and events[2]['steps'] == 7
    assert events[3]['x'] is None  # a non-finite value is null, and the JSON stays valid
    assert session.tally == {'injected': 3, 'rebound': 1, 'exit': 1, 'invalid': 1}
    recorded = [(m.topic, m.data) for m in iter_messages(tmp_path / 'run.mcap')]
    published = [(session.topics[k], d) for k, d in sent.messages]
    assert recorded == published  # the same bytes, in the same order
    assert {t for t, _ in recorded} == {RUN_TOPICS[k][0] for k in ('events', 'clock',
                                                                  'particles')}


def test_session_thins_the_recorded_cloud_on_its_clock(tmp_path) -> None:
    clock = [0]
    params = resolve({'record.mcap': str(tmp_path / 'run.mcap'), 'record.cloud_rate': 10.0})
    session, sent = _session(params, clock=lambda: clock[0])
    for k in range(30):  # 30 frames a second for one second
        clock[0] = int(k * 1e9 / 30)
        session.frame(k / 3000, np.zeros((6, 0)), np.zeros(0), np.zeros(0, np.uint32))
    session.close()
    recorded = [m.topic for m in iter_messages(tmp_path / 'run.mcap')]
    assert sum(k == 'particles' for k, _ in sent.messages) == 30  # every frame published
    assert recorded.count('/particle_sim/particles') == 10 and recorded.count('/clock') == 30


def test_session_takes_a_cloud_rate_changed_at_run_time(tmp_path) -> None:
    clock = [0]
    params = resolve({'record.mcap': str(tmp_path / 'run.mcap'), 'record.cloud_rate': 1.0})
    session, _ = _session(params, clock=lambda: clock[0])
    for k in range(60):  # 30 frames a second for two seconds; 5 Hz from the second second
        if k == 30:
            session.update({'record.cloud_rate': 5.0})
        clock[0] = int(k * 1e9 / 30)
        session.frame(k / 3000, np.zeros((6, 0)), np.zeros(0), np.zeros(0, np.uint32))
    session.close()
    recorded = [m.log_time_ns for m in iter_messages(tmp_path / 'run.mcap')
                if m.topic == '/particle_sim/particles']
    assert sum(t < 1e9 for t in recorded) == 1 and sum(t >= 1e9 for t in recorded) == 5


def test_session_refuses_mcap_and_bag_together(tmp_path) -> None:
    params = resolve({'record.mcap': str(tmp_path / 'a.mcap'), 'record.bag': str(tmp_path / 'b')})
    with pytest.raises(ParameterError, match='record.bag: record.mcap is set too'):
        _session(params)
    assert not (tmp_path / 'a.mcap').exists() and not (tmp_path / 'b').exists()


def test_session_reports_a_failed_write_once_and_goes_on(tmp_path) -> None:
    params = resolve({'record.mcap': str(tmp_path / 'run.mcap')})
    warnings: list[str] = []
    sc = scenario(params)
    sent = Sent()
    session = RecordingSession(params, radius=sc.radius, length=sc.length, kind=sc.kind,
                               clock_ns=lambda: 0, publish=sent, warn=warnings.append)
    session.bag._fail(OSError(28, 'No space left on device'))  # what the writer thread does
    session.event({'type': 'pause', 't': 0.1})
    session.event({'type': 'pause', 't': 0.2})
    assert session.status()['recording'].startswith("recording '") and session.bag is None
    assert [e['type'] for e in sent.events()] == ['pause', 'recording_failed', 'pause']
    assert len(warnings) == 1 and 'recording stopped, the simulation goes on' in warnings[0]


def _intake(**params) -> tuple[RequestIntake, Sent, list[str]]:
    sim = Simulation(scenario(params))
    session, sent = _session(resolve(params))
    warnings: list[str] = []
    return RequestIntake(sim, session, warnings.append), sent, warnings


def test_intake_rejects_by_field_and_counts_every_request() -> None:
    intake, sent, _ = _intake()
    intake.request('{count: 2, diameter: 1.0e-5}')
    intake.request('{count: 2, colour: red}')
    intake.point('map', 'chamber', 0.0, 0.0, 0.1)
    intake.point('chamber', 'chamber', 0.5, 0.0, 0.1)
    intake.apply(time.perf_counter() + 10.0)
    events = sent.events()
    assert [e['type'] for e in events] == ['rejected'] * 3 + ['injected']
    assert [e['field'] for e in events[:3]] == ['colour', 'header.frame_id', 'point']
    assert intake.counts == {'received': 4, 'injected_requests': 1, 'rejected': 3, 'dropped': 0}
    assert intake.session.tally['injected'] == 2 and intake.sim.particles.n == 2
    assert set(intake.rejections) == {'rejected.inject.colour',
                                      'rejected.clicked_point.header.frame_id',
                                      'rejected.clicked_point.point'}


def test_intake_sheds_a_flood_and_applies_within_the_deadline(monkeypatch) -> None:
    monkeypatch.setattr(intake_module, 'MAX_QUEUED_REQUESTS', 5)
    intake, sent, warnings = _intake()
    for _ in range(5 + 30):
        intake.request('{count: 1}')
    assert intake.counts['dropped'] == 30 and len(intake.queue) == 5
    assert intake.shedding() and not intake.shedding()  # once per burst
    assert len(warnings) == intake_module.LOG_BURST  # the rest held back, not logged
    intake.apply(time.perf_counter() - 1.0)  # deadline passed: nothing applied
    assert len(intake.queue) == 5
    intake.apply(time.perf_counter() + 10.0)
    c = intake.counts
    assert not intake.queue and c['received'] == c['injected_requests'] + c['dropped'] == 35


def test_pacer_halves_a_slow_advance_and_reports_the_achieved_factor(monkeypatch) -> None:
    sim = Simulation(scenario({'real_time_factor': 0.3, 'publish_rate': 30.0}))
    pacer = TickPacer(sim)
    clock = iter(np.arange(0.0, 100.0, 0.02))  # each perf_counter call 20 ms later
    monkeypatch.setattr('particle_sim.ros.pacing.time.perf_counter', lambda: next(clock))
    sim.advance = lambda dt: EventBatch.empty(0.1, 0.5)  # an engine as slow as the clock
    for wall in range(3):
        pacer.start()
        sim.t += 0.3 / 30 / 2 ** pacer.division
        pacer.advance()
        pacer.end(float(wall))
    # 20 ms of a 33 ms period is over the engine's budget (0.95 of it less the tick's own 20
    # ms), but no particle took a step: no division
    assert pacer.division == 0
    assert pacer.achieved_rtf(paused=False) == pytest.approx(0.01)
    assert pacer.achieved_rtf(paused=True) == 0.0
    figures = pacer.figures()
    assert figures['tick_period_ms'] == pytest.approx(1e3 / 30)


class CostlyEngine:
    """A stand-in engine on a fake clock: each of its `live` particles takes dt / `natural_step`
    steps an advance of dt (the tracer runs past the advance's end rather than cutting a step
    there), and the advance takes `cost(steps)` s of wall time; the rest of each tick takes
    `rest` s, and `serial` s more outside its kernel (whose time it reports in
    `kernel_seconds`, as `Simulation.advance` does)."""

    def __init__(self, monkeypatch, live: int, natural_step: float, cost,
                 rest: float = 1e-3, serial: float = 0.0) -> None:
        self.now, self.rest, self.serial = 0.0, rest, serial
        monkeypatch.setattr('particle_sim.ros.pacing.time.perf_counter', lambda: self.now)
        self.sim = Simulation(scenario({'real_time_factor': 0.01, 'publish_rate': 30.0}))
        self.sim.particles.n = live
        self.natural_step, self.cost = natural_step, cost
        self.sim.advance = self._advance
        self.pacer = TickPacer(self.sim)

    def _advance(self, dt: float) -> EventBatch:
        steps = round(self.sim.particles.n * dt / self.natural_step)
        kernel = self.cost(steps)
        self.now += kernel + self.serial
        self.sim.kernel_seconds = kernel
        self.sim.accepted_steps += steps
        self.sim.t += dt
        return EventBatch.empty(0.1, 0.5)

    def ticks(self, k: int) -> list[int]:
        """The division after each of k ticks, each tick's advance begun at its end and run on
        the engine thread, as the node does (collected here rather than in the next tick, so
        that the fake clock is read by one thread at a time)."""
        seen = []
        for _ in range(k):
            self.pacer.start()
            self.now += self.rest
            self.pacer.end(self.now)
            self.pacer.begin()
            self.pacer.collect()
            seen.append(self.pacer.division)
        return seen


def test_pacer_divides_a_steadily_slow_engine_and_restores_the_step_when_it_fits(
        monkeypatch) -> None:
    nominal = 0.01 / 30
    # s of wall time per particle-step, and per advance whatever the steps (0.7 steps a particle)
    cost = {'step': 0.9e-6, 'advance': 6.3e-3}
    engine = CostlyEngine(monkeypatch, 10_000, nominal / 4,
                          lambda steps: cost['step'] * steps + cost['advance'])
    seen = engine.ticks(60)  # 42.3 ms an advance at the nominal step: 4 steps a particle
    assert seen[:4] == [0, 0, 0, 0] and seen[4] == 1  # judged on five advances, not one
    # settled, not flapping: the budget is TICK_BUDGET (0.95) of the period less the tick's own
    # 1 ms, 30.7 ms; 24.3 ms at 1/2 fits, and twice the step is predicted at 44.6 ms
    assert seen[-20:] == [1] * 20
    figures = engine.pacer.figures()
    assert figures['step_division'] == 1
    assert figures['engine_budget_ms'] == pytest.approx(1e3 / 30 * TICK_BUDGET - 1.0)
    assert figures['engine_ms_p99'] == pytest.approx(42.3)  # the advances before dividing
    cost.update(step=0.3e-6, advance=2.5e-3)  # the machine got faster: 14.5 ms fits again
    assert engine.ticks(20)[-1] == 0


def test_pacer_predicts_twice_the_step_from_the_kernel_alone(monkeypatch) -> None:
    """The advance's work outside the tracer kernel (8 ms: the removal, the events) does not
    double with the step: at 2^1 (19.7 ms, 11.7 of them the kernel) twice the step is predicted
    at 8 + 11.7 (2 + 0.4) / (1 + 0.4) = 28.1 ms, within the 30.7 ms budget (the whole advance
    doubled would be 33.8 ms), and it fits: 28.7 ms at 2^0, where the step then stays."""
    nominal = 0.01 / 30
    engine = CostlyEngine(monkeypatch, 10_000, nominal / 2,
                          lambda steps: 0.9e-6 * steps + 2.7e-3, serial=8e-3)
    engine.pacer.division = 1
    seen = engine.ticks(30)
    assert seen[:4] == [1] * 4 and seen[-20:] == [0] * 20
    assert engine.pacer.figures()['engine_ms_p50'] == pytest.approx(28.7)


def test_pacer_gives_the_engine_what_the_rest_of_the_tick_leaves(monkeypatch) -> None:
    nominal = 0.01 / 30
    costs = []
    for rest in (1e-3, 10e-3):  # the tick's own work (requests, publishing, recording), s
        engine = CostlyEngine(monkeypatch, 10_000, nominal / 4,
                              lambda steps: 0.9e-6 * steps + 6.3e-3, rest=rest)
        costs.append(engine.ticks(40)[-1])
    # 24.3 ms at 1/2 fits in 30.7 ms (the budget less 1 ms) but not in 21.7 ms (less 10 ms),
    # where 15.3 ms at 1/4 does (a fixed half-period budget, 16.7 ms, gave 1/4 for both)
    assert costs == [1, 2]


def test_pacer_runs_the_advance_on_its_thread_and_raises_its_error_in_collect() -> None:
    """The advance runs on the engine thread, `engine_idle` clear meanwhile (also when it
    fails) and through a tick; its error is raised in collect()."""
    sim = Simulation(scenario({'real_time_factor': 0.01, 'publish_rate': 30.0}))
    sim.add_particles(np.array([[0.05, 0.0, 0.2]]), None, 25e-6, 300.0)
    pacer = TickPacer(sim)
    advance, threads = sim.advance, []

    def on_which_thread(dt: float) -> EventBatch:
        threads.append(threading.get_ident())
        assert not pacer.engine_idle.is_set()  # the recording's writer waits meanwhile
        return advance(dt)

    sim.advance = on_which_thread
    assert pacer.collect() is None  # nothing in flight
    assert pacer.engine_idle.is_set()
    pacer.begin()
    with pytest.raises(RuntimeError, match='already in flight'):
        pacer.begin()
    batch = pacer.collect()
    assert isinstance(batch, EventBatch) and sim.t == pytest.approx(0.01 / 30)
    assert len(threads) == 1 and threads[0] != threading.get_ident()  # not the caller's
    assert pacer.engine_idle.is_set()
    assert pacer.collect() is None
    sim.advance = lambda dt: 1 / 0
    pacer.begin()
    with pytest.raises(ZeroDivisionError):
        pacer.collect()
    assert pacer.collect() is None  # the failed advance is not in flight any more
    assert pacer.engine_idle.is_set()
    pacer.start()  # a tick holds the writer too, until its advance is done or none follows
    assert not pacer.engine_idle.is_set()
    pacer.idle()
    assert pacer.engine_idle.is_set()
    pacer.close()


def test_pacer_ignores_a_single_slow_tick(monkeypatch) -> None:
    spikes = iter([200e-3] + [5e-3] * 100)  # one tick the neighbours took, then a light engine
    engine = CostlyEngine(monkeypatch, 1000, 1e-4, lambda steps: next(spikes))
    assert set(engine.ticks(20)) == {0}


def test_health_warns_when_shedding_and_shows_the_confinement() -> None:
    intake, _, _ = _intake()
    pacer = TickPacer(intake.sim)
    intake.session.tally.update({'injected': 4, 'exit': 1, 'headwall': 1, 'wall_impact': 1})
    intake.counts['dropped'] = 2
    ok, message, values = health(pacer, intake, intake.session.status(), paused=True)
    assert not ok and message == 'overloaded: shedding requests'
    assert values['confinement'] == f'{1 / 3:.6f}' and values['dropped_requests'] == 2
    assert values['recording'] == 'off' and values['headwall'] == 1
    ok, message, _ = health(pacer, intake, {'recording': 'on'}, paused=True)
    assert ok and message == 'ok'


def test_marker_board_draws_particles_impacts_fates_and_trails() -> None:
    sim = Simulation(scenario({}))
    sim.add_particles(np.array([[0.01, 0.0, 0.1], [0.02, 0.0, 0.2]]), None,
                      np.array([1e-5, 2e-5]), np.array([30.0, 30.0]))
    board = MarkerBoard(0.1, 'chamber', trail_length=3)
    for _ in range(3):
        board.frame(sim.particles)
    batch = EventBatch(np.array([WALL, EXIT], np.int8), np.array([7, 8], np.uint32),
                       np.zeros(2), np.array([[0.1, 0, 0.2, 0, 0, 0], [0, 0, 0.5, 0, 0, 0]]),
                       np.full(2, 1e-5), np.full(2, 30.0), ['', ''], 0.1, 0.5,
                       np.ones(2, np.int64), np.zeros(2, np.int64),
                       np.array([WALL, EXIT], np.int8), np.array([STICK, NO_OUTCOME], np.int8),
                       np.full(2, NO_GUARD, np.int8),
                       np.zeros(2, np.int64), np.zeros((2, 3)))
    board.events(batch, cap=10)
    cells = sim.hot_spots.surface_cells('energy')
    msg = deserialize_message(board.markers(sim.particles, 10, 123, cells), MarkerArray)
    by_ns = {m.ns: m for m in msg.markers}
    assert len(by_ns['particles'].points) == 2 and len(by_ns['wall_impacts'].points) == 1
    assert len(by_ns['fates'].points) == 2 and by_ns['trails'].points  # 2 particles x 2 lines
    assert all(m.header.frame_id == 'chamber' for m in msg.markers)
    board.clear(trail_length=3)
    msg = deserialize_message(board.markers(sim.particles, 10, 124, cells), MarkerArray)
    assert {m.ns: len(m.points) for m in msg.markers}['wall_impacts'] == 0

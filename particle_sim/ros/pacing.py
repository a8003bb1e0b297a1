"""Tick pacing of the node (no ROS): how far the engine advances per tick, on which thread, and
what the ticks achieved (tick times, intervals, steps, the real-time factor over the last
RTF_WINDOW s).

The engine advances on its own thread, between ticks: a tick collects the advance the last one
began (`collect`), applies requests and publishes the state, and then begins the next advance
(`begin`), which runs while the node waits for its next period (the tracer's kernel releases the
GIL, so the node's callbacks run beside it). `engine_idle` is clear from a tick's start until
the advance it begins is done (or `idle`, when none follows): the recording's writer thread waits
for it (`recording.mcap_writer`, its gate), so that the copies and the compression of the tick's
messages take neither the engine's two cores nor the GIL from the tick; they run between the
advance's end and the next tick. The engine's budget is what the rest of the tick leaves of
TICK_BUDGET of the period: TICK_BUDGET less the median of the last PACING_WINDOW ticks' own work
(tick time less the wait for the engine), at least MIN_ENGINE_BUDGET.

A tick advances the engine by real_time_factor / publish_rate over 2^k simulated seconds. The
pacer judges the engine by the median of its last PACING_WINDOW advances at the current k (one
slow tick, a neighbour's doing on a shared machine, moves nothing): k grows by one when that
median is over the budget (unless its particles took fewer than MIN_STEPS_TO_DIVIDE steps each:
then the tick waits and rcl skips periods), and shrinks by one when the advance at twice the step
is predicted to fit in the budget. The tracer keeps each particle's own steps whatever the ticks
(it runs past a tick's end and publishes its dense output, `engine.stepper`), so twice the step
takes twice the steps, and an advance costs each particle about OUTPUT_STEPS steps' worth
whatever its steps (that output): a particle taking s steps a tick costs s + q now and 2 s + q at
twice the step, and the prediction is the median of the advances' tracer kernels times
(2 s + q) / (s + q), plus the median of the rest of each advance (the removal of the particles
that left, the events: the same whatever the step; `Simulation.kernel_seconds`). q is set below
the measured cost, so the prediction errs high and the step does not flap. The tick stays
bounded and the achieved real-time factor in /diagnostics falls instead, and rises again as soon
as the work allows. (Powers of two, so a re-simulation recovers the exact step from the recorded
stamps.)
"""

from __future__ import annotations

import statistics
import threading
import time
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np

from ..engine.events import EventBatch
from ..engine.simulation import Simulation

REQUEST_BUDGET = 0.25  # fraction of the tick period spent applying queued requests
# Fractions of the tick period: what a tick's own work and the engine's advance may fill
# together (the rest is the timer's jitter), and the least the engine may take. A tick is on
# time while the two fit in the period, so the step is divided only near it: at 0.85 this
# machine's slow bursts (the same advance 1.5x slower for 5-50 ticks) divided the step with the
# ticks still on time, and each division halved the progress for five ticks or more (in-process
# node at 20 000 of the mix, four alternations: the achieved real-time factor over the last 2 s
# 0.0100 four times at 0.95 against 0.0079-0.0100 at 0.85, ticks over 40 ms 0-1 of 59 either
# way; BENCHMARKS.md).
TICK_BUDGET, MIN_ENGINE_BUDGET = 0.95, 0.25
MAX_TICK_DIVISION = 20  # a slowed tick advances at least the nominal step over 2^this
# Tracer steps per particle in an advance below which a shorter advance saves little: what is
# left is the cost of each particle's state at the tick's time, whatever its steps (bench/soak.py,
# when every tick still cut each particle's step at its end: at ~15 000 live particles one step
# each filled the budget, and shortening the advance drove the achieved real-time factor to 1e-9
# without making the tick any shorter).
MIN_STEPS_TO_DIVIDE = 1.5
PACING_WINDOW = 5  # advances at one step whose median the pacer judges
# What an advance costs a particle whatever its steps, in steps (the dense output): measured
# 0.45-0.57 (1-50 um mix, 1/3 ms ticks, advances without steps against ticks with them); the
# prediction takes less, so it errs high.
OUTPUT_STEPS = 0.4
TICK_WINDOW = 300  # ticks in the tick-time percentiles
RTF_WINDOW = 2.0  # s of wall time for the achieved real-time factor


class TickPacer:
    """Paces `sim` at `publish_rate` Hz and `real_time_factor` (read from its scenario)."""

    def __init__(self, sim: Simulation) -> None:
        self.sim = sim
        self.division = 0  # a tick advances the nominal step over 2^this
        self.tick_ms: deque[float] = deque(maxlen=TICK_WINDOW)
        self.interval_ms: deque[float] = deque(maxlen=TICK_WINDOW)
        self.engine_ms: deque[float] = deque(maxlen=TICK_WINDOW)  # wall ms of each advance
        self.steps: deque[tuple[int, int]] = deque(maxlen=TICK_WINDOW)  # accepted, rejected
        self._progress: deque[tuple[float, float]] = deque()  # (wall s, simulation s)
        self._last_start = 0.0
        self._used: deque[float] = deque(maxlen=PACING_WINDOW)  # fractions of the period
        self._kernel: deque[float] = deque(maxlen=PACING_WINDOW)  # of which the tracer kernel
        self._rest: deque[float] = deque(maxlen=PACING_WINDOW)  # the ticks' own work, as fractions
        self._waited = 0.0  # s this tick waited for the engine
        self._thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix='particle_sim-engine')
        self._in_flight: Future[EventBatch] | None = None
        self.engine_idle = threading.Event()  # clear through a tick and its advance (docstring)
        self.engine_idle.set()

    @property
    def rate(self) -> float:
        return self.sim.scenario['publish_rate']

    def start(self) -> None:
        """A tick begins (the recording's writer waits from now: module docstring)."""
        self.engine_idle.clear()
        now = time.perf_counter()
        if self._last_start:
            self.interval_ms.append(1e3 * (now - self._last_start))
        self._last_start = now
        self._waited = 0.0

    def request_deadline(self) -> float:
        """The perf_counter deadline for applying requests, from now (after the wait for the
        engine, so that a late advance does not eat the requests' share)."""
        return time.perf_counter() + REQUEST_BUDGET / self.rate

    def begin(self) -> None:
        """Begin the next advance on the engine thread (`advance`); `collect` takes its events.
        Nothing may touch the simulation until `collect` has returned."""
        if self._in_flight is not None:
            raise RuntimeError('an advance is already in flight')
        self.engine_idle.clear()
        self._in_flight = self._thread.submit(self._advance_then_idle)

    def idle(self) -> None:
        """No advance follows this tick (paused): the recording's writer may write now."""
        self.engine_idle.set()

    def _advance_then_idle(self) -> EventBatch:
        try:
            return self.advance()
        finally:
            self.engine_idle.set()

    def collect(self) -> EventBatch | None:
        """Wait for the advance in flight, if any: its events (None when there was none). An
        exception raised in the advance is raised here."""
        if self._in_flight is None:
            return None
        start = time.perf_counter()
        try:
            return self._in_flight.result()
        finally:
            self._in_flight = None
            self._waited += time.perf_counter() - start

    def close(self) -> None:
        """Wait for the advance in flight and stop the engine thread."""
        self._thread.shutdown(wait=True)

    def engine_budget(self) -> float:
        """The fraction of the period the engine may take (module docstring)."""
        rest = statistics.median(self._rest) if self._rest else 0.0
        return max(MIN_ENGINE_BUDGET, TICK_BUDGET - rest)

    def advance(self) -> EventBatch:
        """Advance the engine by this tick's step (module docstring); its events."""
        sim = self.sim
        dt = sim.scenario['real_time_factor'] / self.rate / 2**self.division
        before, live = (sim.accepted_steps, sim.rejected_steps), sim.particles.n
        start = time.perf_counter()
        batch = sim.advance(dt)
        elapsed = time.perf_counter() - start
        self.engine_ms.append(1e3 * elapsed)
        used = elapsed * self.rate  # fraction of the period
        taken = sim.accepted_steps + sim.rejected_steps - sum(before)
        self._pace(used, sim.kernel_seconds * self.rate, taken / live if live else 0.0)
        self.steps.append((sim.accepted_steps - before[0], sim.rejected_steps - before[1]))
        return batch

    def _pace(self, used: float, kernel: float, per_particle: float) -> None:
        """Divide or restore the step from this advance's share of the period, its kernel's
        share, and its steps per particle (module docstring)."""
        self._used.append(used)
        self._kernel.append(kernel)
        if len(self._used) < PACING_WINDOW:
            return
        typical, budget = statistics.median(self._used), self.engine_budget()
        if (typical > budget and self.division < MAX_TICK_DIVISION
                and per_particle > MIN_STEPS_TO_DIVIDE):
            self._divide(1)
            return
        if self.division == 0:
            return
        kernel = statistics.median(self._kernel)
        rest = statistics.median(u - k for u, k in zip(self._used, self._kernel, strict=True))
        doubled = kernel * (2.0 * per_particle + OUTPUT_STEPS) / (per_particle + OUTPUT_STEPS)
        if rest + doubled <= budget:
            self._divide(-1)

    def _divide(self, by: int) -> None:
        """The step's division changes by `by`; the advances at the old step are forgotten."""
        self.division += by
        self._used.clear()
        self._kernel.clear()

    def end(self, wall: float) -> None:
        """A tick ends at `wall` (monotonic s): its time and the progress of simulated time."""
        self._progress.append((wall, self.sim.t))
        while wall - self._progress[0][0] > RTF_WINDOW:
            self._progress.popleft()
        tick = time.perf_counter() - self._last_start
        self.tick_ms.append(1e3 * tick)
        self._rest.append((tick - self._waited) * self.rate)

    def forget_progress(self) -> None:
        """After a pause, a reset or a change of rate: the achieved factor starts again."""
        self._progress.clear()

    def achieved_rtf(self, paused: bool) -> float:
        """Simulated s per wall s over the last RTF_WINDOW s (0 while paused)."""
        if paused or len(self._progress) < 2:
            return 0.0
        (w0, t0), (w1, t1) = self._progress[0], self._progress[-1]
        return (t1 - t0) / (w1 - w0) if w1 > w0 else 0.0

    def figures(self) -> dict[str, float]:
        """Tick and engine time percentiles, intervals, steps per tick and the step's
        division, for /diagnostics."""
        ticks = np.array(self.tick_ms) if self.tick_ms else np.zeros(1)
        p50, p99 = np.percentile(ticks, [50, 99])
        engine = np.percentile(np.array(self.engine_ms) if self.engine_ms else np.zeros(1),
                               [50, 99])
        steps = np.array(self.steps) if self.steps else np.zeros((1, 2))
        intervals = np.array(self.interval_ms) if self.interval_ms else np.zeros(1)
        return {'tick_ms_p50': p50, 'tick_ms_p99': p99, 'engine_ms_p50': engine[0],
                'engine_ms_p99': engine[1], 'step_division': self.division,
                'engine_budget_ms': 1e3 * self.engine_budget() / self.rate,
                'tick_interval_ms_p99': np.percentile(intervals, 99),
                'tick_interval_ms_max': intervals.max(), 'tick_period_ms': 1e3 / self.rate,
                'steps_per_tick': steps[:, 0].mean(),
                'rejected_steps_per_tick': steps[:, 1].mean()}

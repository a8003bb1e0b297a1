"""What /diagnostics says about the node (no ROS): the status and its key-value figures.

WARN with a message when the node falls behind real time (tick time over the period, or the
achieved real-time factor under 0.9 of the requested one), sheds requests, or its recording
failed or stopped; OK otherwise. The figures: live count and simulated time, tick times, the
engine's (`engine_ms_p50`, `engine_ms_p99`: wall ms of an advance, which runs between ticks;
`engine_budget_ms`: what the pacer lets it take) and the pacer's `step_division` k (a tick
advances the nominal step over 2^k, `pacing`), the real-time factor requested and achieved,
tracer steps, the request counts of the intake (received = injected + rejected + dropped once
the queue is empty), the fates, the confinement fraction (`engine.confinement`), the recording
state, and the rejections per source and field.
"""

from __future__ import annotations

import math
from typing import Any

from ..engine.confinement import DEFINITION
from .intake import MAX_QUEUED_REQUESTS, RequestIntake
from .pacing import TickPacer

DIAGNOSTICS_PERIOD = 1.0  # s


def health(pacer: TickPacer, intake: RequestIntake, recording: dict[str, Any],
           paused: bool) -> tuple[bool, str, dict[str, Any]]:
    """(ok, message, values) of the node's DiagnosticStatus."""
    sim, tally = pacer.sim, intake.session.tally
    f = pacer.figures()
    requested = sim.scenario['real_time_factor']
    achieved = pacer.achieved_rtf(paused)
    shedding = intake.shedding()
    error = recording['recording'] if recording['recording'] not in ('on', 'off') else ''
    behind = not paused and (f['tick_ms_p99'] > f['tick_period_ms']
                             or achieved < 0.9 * requested)
    problems = [text for bad, text in (
        (behind, 'falling behind real time'), (shedding, 'overloaded: shedding requests'),
        (bool(error), 'recording ' + ('stopped' if error.startswith('stopped') else 'failed')))
        if bad]
    c = intake.counts
    confinement = tally.confinement
    values = {
        'live_particles': sim.particles.n, 'sim_time_s': f'{sim.t:.6f}',
        **{k: f'{f[k]:.3f}' for k in ('tick_ms_p50', 'tick_ms_p99', 'tick_interval_ms_p99',
                                      'tick_interval_ms_max', 'tick_period_ms',
                                      'engine_ms_p50', 'engine_ms_p99', 'engine_budget_ms')},
        'step_division': f['step_division'],
        'real_time_factor': requested, 'real_time_factor_achieved': f'{achieved:.4g}',
        'paused': paused, 'steps_per_tick': f'{f["steps_per_tick"]:.1f}',
        'rejected_steps_per_tick': f'{f["rejected_steps_per_tick"]:.1f}',
        'steps_total': sim.accepted_steps, 'rejected_steps_total': sim.rejected_steps,
        'injected': tally['injected'], 'requests_received': c['received'],
        'requests_injected': c['injected_requests'], 'rejected_requests': c['rejected'],
        'dropped_requests': c['dropped'], 'queued_requests': len(intake.queue),
        'max_queued_requests': MAX_QUEUED_REQUESTS, 'shedding': shedding,
        'wall_impacts': tally['wall_impact'], 'headwall': tally['headwall'],
        'exits': tally['exit'], 'invalid': tally['invalid'], 'rebounds': tally['rebound'],
        'confinement': 'n/a' if math.isnan(confinement) else f'{confinement:.6f}',
        'confinement_definition': DEFINITION,
        **recording, **dict(sorted(intake.rejections.items())),
    }
    return not problems, '; '.join(problems) or 'ok', values

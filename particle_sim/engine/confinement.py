"""The confinement fraction, defined once (SPEC §3), and the fate tally it is computed from.

Confinement fraction = exits among the particles whose fate is known (exit, wall_impact,
headwall): the share of particles the chamber carried out through the exit plane rather than
onto a wall. Particles still live, and `invalid` ones (removed for a non-finite state), have no
known fate and are not counted. Undefined (NaN) while no fate is known. Every place that shows
it (demo and `run` summaries, the Rerun series, /diagnostics, a sweep's summary.csv) calls
`confinement_fraction` and says what it is with `DEFINITION`.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping

KNOWN_FATES = ('exit', 'wall_impact', 'headwall')
DEFINITION = 'exits among the particles whose fate is known (exit, wall_impact, headwall)'


def confinement_fraction(counts: Mapping[str, int]) -> float:
    """exit / (exit + wall_impact + headwall) of the event counts by type name; NaN if that
    sum is 0."""
    known = known_fates(counts)
    return counts.get('exit', 0) / known if known else math.nan


def known_fates(counts: Mapping[str, int]) -> int:
    """exit + wall_impact + headwall of the event counts by type name."""
    return sum(counts.get(name, 0) for name in KNOWN_FATES)


def describe(counts: Mapping[str, int]) -> str:
    """'confinement 0.895 (exits among the 200 particles whose fate is known: ...)', for
    summaries and logs."""
    value = confinement_fraction(counts)
    shown = 'n/a' if math.isnan(value) else f'{value:.3f}'
    return (f'confinement {shown} (exits among the {known_fates(counts)} particles whose fate '
            'is known: exit, wall_impact, headwall)')


class FateTally(Counter):
    """Particles injected and events by type name (`injected`, `wall_impact`, `headwall`,
    `exit`, `invalid`, and whatever other event types the engine reports); `update` adds."""

    @property
    def confinement(self) -> float:
        return confinement_fraction(self)


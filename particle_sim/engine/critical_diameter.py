"""The critical diameter: the smallest particle that reaches the wall, by bisection in D.

"Reaching the wall" is the particle's first contact with the side wall (at r = wall_radius_ratio
a, or D/2 inside it with `walls.contact: surface`): its wall_impact event, or a rebound there
when the side wall rebounds (`walls.side.model`). A `Start`
is everything of a particle but its size: position, velocity and density. Particles are
independent (one-way coupling, each on its own error-controlled steps), so many (start, D) pairs
advanced in one Simulation get the fates each would have alone: one call evaluates a batch.

A `Bracket` (lower, upper) holds the largest diameter seen not to reach the wall and the
smallest seen to reach it; each evaluation of its midpoint halves it. The bisection assumes the
fate is monotone in D; `monotone_violations` finds diameters that contradict a final bracket.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..physics.parameters import Scenario
from .injection import sample_request
from .request import InjectionRequest
from .simulation import Simulation
from .stepper import WALL


@dataclass(frozen=True)
class Start:
    """A particle's start but its diameter: position (m), velocity (m/s), density (kg/m^3)."""

    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    density: float


def request_start(sc: Scenario, request: InjectionRequest, seed: int) -> Start:
    """The start of the first particle of `request` (count taken as 1) drawn with `seed`;
    its diameter is left to the bisection."""
    sim = Simulation(sc)
    pos, vel, _, rho = sample_request(dataclasses.replace(request, count=1), sc,
                                      np.random.default_rng(seed), sim.gas_velocity)
    return Start(tuple(pos[0].tolist()), tuple(vel[0].tolist()), float(rho[0]))


def reaches_wall(sc: Scenario, starts: Sequence[Start], diameters: Sequence[float],
                 end: float) -> np.ndarray:
    """Whether particle k, from starts[k] with diameters[k] (m), has hit the wall by simulation
    time `end` (s); one Simulation for the whole batch. Bool array."""
    sim = Simulation(sc)
    ids = sim.add_particles(np.array([s.position for s in starts]),
                            np.array([s.velocity for s in starts]),
                            np.asarray(diameters, float), np.array([s.density for s in starts]))
    hit = set()
    for batch in sim.run(end, end, until_done=True):
        hit.update(int(i) for i in batch.ids[batch.contact & (batch.boundary == WALL)])
    return np.array([int(i) in hit for i in ids], bool)


@dataclass(frozen=True)
class Bracket:
    """lower (m): the largest diameter seen not to reach the wall; upper (m): the smallest seen
    to reach it; evaluations: diameters evaluated so far."""

    lower: float
    upper: float
    evaluations: int

    @property
    def midpoint(self) -> float:
        return 0.5 * (self.lower + self.upper)

    def narrowed(self, midpoint_reached: bool) -> Bracket:
        """The half of the bracket that holds the critical diameter, after the midpoint's fate."""
        mid = self.midpoint
        if midpoint_reached:
            return Bracket(self.lower, mid, self.evaluations + 1)
        return Bracket(mid, self.upper, self.evaluations + 1)

    def steps_to(self, precision: float) -> int:
        """Bisection steps until upper - lower <= precision (m)."""
        width = self.upper - self.lower
        return max(0, math.ceil(math.log2(width / precision))) if width > precision else 0


def end_problem(low: float, high: float, low_reached: bool, high_reached: bool) -> str | None:
    """Why [low, high] (m) brackets no critical diameter, or None if it does."""
    if low_reached:
        return f'threshold.min {low:g} m already reaches the wall'
    if not high_reached:
        return f'threshold.max {high:g} m does not reach the wall'
    return None


def bisect(sc: Scenario, starts: Sequence[Start], brackets: Sequence[Bracket],
           precision: float, end: float) -> list[Bracket]:
    """Narrow every bracket (one per start, the ends already evaluated) to `precision` (m),
    evaluating one midpoint per open bracket per round, all in one Simulation."""
    brackets = list(brackets)
    while True:
        open_k = [k for k, b in enumerate(brackets) if b.steps_to(precision)]
        if not open_k:
            return brackets
        reached = reaches_wall(sc, [starts[k] for k in open_k],
                               [brackets[k].midpoint for k in open_k], end)
        for k, hit in zip(open_k, reached, strict=True):
            brackets[k] = brackets[k].narrowed(bool(hit))


def monotone_violations(bracket: Bracket, diameters: Sequence[float],
                        reached: Sequence[bool]) -> list[float]:
    """Diameters (m) whose fate contradicts the bracket: below lower yet reaching the wall, or
    at or above upper yet not."""
    return [float(d) for d, hit in zip(diameters, reached, strict=True)
            if (d < bracket.lower and hit) or (d >= bracket.upper and not hit)]

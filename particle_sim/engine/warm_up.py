"""Compile (or load from numba's cache) the kernels the node and `particle-sim run` use.

The engine is driven through its public API, briefly, in both chambers: a request with the
1-50 um mix, direct additions, a short `run`, the gas velocity, the particle acceleration and
`Simulation.warm_up` (whose particle is removed).
Whatever kernels the stepper has are thus compiled with the signatures its callers give them
(`make setup` runs this through `particle-sim warm-up`; kernel_cache shares the result with
every copy of the package, a colcon install's too).
"""

from __future__ import annotations

import numpy as np

from ..physics.parameters import scenario
from .request import parse_request
from .simulation import Simulation

CHAMBERS = ('bv', 'srm')
REQUEST = ('{count: 6, position: {r: 0.5, z: 0.5}, spread: {r: 0.4, theta: 6.283, z: 0.4}, '
           'diameter: {min: 1.0e-6, max: 50.0e-6, distribution: log-uniform}, label: warm-up}')
DURATION = 2e-4  # s of simulated time
INTERVAL = 1e-4  # s per advance


def warm_up(chambers: tuple[str, ...] = CHAMBERS) -> None:
    """Run each chamber's default scenario for DURATION; nothing is kept."""
    for kind in chambers:
        sim = Simulation(scenario({'chamber': kind}))
        sim.inject(parse_request(REQUEST, sim.request_defaults()))
        sc = sim.scenario
        points = np.array([[0.3 * sc.radius, 0.0, 0.5 * sc.length]])
        diameter, density = np.array([sc['particle.diameter']]), np.array([1000.0])
        sim.add_particles(points, None, diameter, density)
        for _ in sim.run(DURATION, INTERVAL):
            pass
        sim.acceleration(points, sim.gas_velocity(points), diameter, density)
        sim.warm_up()  # what a run compiles only when a particle leaves

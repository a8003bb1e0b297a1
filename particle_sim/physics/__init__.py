"""particle_sim.physics layer (see docs/ARCHITECTURE.md)."""

from .. import kernel_cache  # noqa: F401  (numba caches this layer's kernels per sources)

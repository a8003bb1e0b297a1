"""particle_sim: Lagrangian particle trajectories in rocket-chamber flows (Katta 2011)."""

from . import kernel_cache as _kernel_cache

_kernel_cache.install()  # before any kernel is decorated: one numba cache for every copy

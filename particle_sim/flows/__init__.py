"""Analytic chamber mean flows, nondimensional (see docs/ARCHITECTURE.md and docs/FLOWS.md)."""

from .. import kernel_cache  # noqa: F401  (numba caches this layer's kernels per sources)
from .axisymmetric import AxisymmetricFlow, cartesian_sample, cartesian_velocity, sample_points
from .bidirectional_vortex import BidirectionalVortex, bv_profile
from .solid_rocket_motor import SolidRocketMotor, srm_profile

__all__ = [
    "AxisymmetricFlow",
    "BidirectionalVortex",
    "SolidRocketMotor",
    "bv_profile",
    "cartesian_sample",
    "cartesian_velocity",
    "sample_points",
    "srm_profile",
]

"""particle_sim.ros layer (see docs/ARCHITECTURE.md)."""

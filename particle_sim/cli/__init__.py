"""particle_sim.cli layer (see docs/ARCHITECTURE.md)."""

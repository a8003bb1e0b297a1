"""particle_sim.engine layer (see docs/ARCHITECTURE.md)."""

"""particle_sim.physics layer (see docs/ARCHITECTURE.md)."""

"""particle_sim.studies layer (see docs/ARCHITECTURE.md)."""

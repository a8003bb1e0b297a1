"""particle_sim.recording layer (see docs/ARCHITECTURE.md)."""

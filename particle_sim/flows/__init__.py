"""particle_sim.flows layer (see docs/ARCHITECTURE.md)."""

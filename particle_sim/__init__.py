"""particle_sim: Lagrangian particle trajectories in rocket-chamber flows (Katta 2011)."""

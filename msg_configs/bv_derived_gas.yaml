# Bidirectional vortex, thesis Table 3-2, with the gas density derived from V (reading A).
#   particle-sim run --params msg_configs/bv_derived_gas.yaml
#
# Table 3-2 gives U, a, kappa and V but neither mu nor rho_f. This file derives the gas
# (gas.density: 0.0): Re = V / (2 pi kappa) (eq. 3.29) = 795.8, nu = U a / Re = 6.28e-3 m^2/s,
# rho_f = mu / nu = 4.77e-3 kg/m^3 with mu = 3.0e-5 Pa s: about 60x lighter than the SRM gas of
# msg_configs/bv_reference.yaml (the flow field is the same; rho_p = density_ratio * rho_f and so
# the response times change). This reading does not reproduce the thesis: every particle up to
# 50 um stays in the inner vortex and exits (REPRODUCTION.md, reading A).
particle_sim:
  ros__parameters:
    chamber: bv
    chamber_radius: 0.1
    length_ratio: 5.0
    bv:
      inlet_velocity: 50.0
      kappa: 0.05
      vortex_reynolds: 250.0
    srm:
      wall_velocity: 1.0
      epsilon: 0.001
      flow: viscous
    gas:
      viscosity: 3.0e-5
      density: 0.0
    particle:
      diameter: 25.0e-6
      density_ratio: 100.0
    forces:
      drag: true
      drag_law: schiller_naumann
      faxen: true
      virtual_mass: true
      pressure_gradient: true
      saffman: true
      gravity: true
    gravity: [0.0, 0.0, -9.81]
    walls:                      # what each wall does to a particle (README, "Walls")
      contact: centre           # centre | surface (older name: wall_contact: center | surface)
      max_rebounds: 100
      side:
        model: stick            # stick | rebound | escape
        restitution: 1.0        # e: normal velocity reversed and scaled by e (rebound)
        friction: 0.0           # mu: tangential velocity scaled by 1 - mu (rebound)
      headwall:
        model: stick
        restitution: 1.0        # e: normal velocity reversed and scaled by e (rebound)
        friction: 0.0           # mu: tangential velocity scaled by 1 - mu (rebound)
    wall_radius_ratio: 1.0
    max_step: 1.0e-2
    tolerance: 1.0e-9
    publish_rate: 30.0
    real_time_factor: 0.01
    max_particles: 200000
    max_request_count: 100000
    trail_length: 50
    markers:
      max_particles: 5000
      rate: 10.0
    frame_id: chamber
    seed: 0
    record:
      mcap: ""
      rrd: ""

# Bidirectional vortex reference case: thesis Table 3-2, reference column, with every force of
# chapter 2 on.
#   ros2 run particle_sim particle_sim_node --ros-args --params-file msg_configs/bv_reference.yaml
#   particle-sim run --params msg_configs/bv_reference.yaml
#
# Gas: Table 3-2 gives U, a, kappa and V but neither mu nor rho_f. This file takes the SRM gas
# (Table 3-1: mu = 3.0e-5 Pa s, nu = eps a U_w = 1.0e-4 m^2/s, rho_f = 0.3 kg/m^3), the reading
# that reproduces the thesis's wall-impact thresholds (REPRODUCTION.md, reading B). The other
# reading, rho_f derived from V (rho_f = 4.77e-3 kg/m^3), is msg_configs/bv_derived_gas.yaml;
# msg_configs/bv_thesis.yaml is this case with the thesis's drag-only model and wall at r/a = 0.99
# (Figs. 5-4 to 5-9; what `make run` shows).
# real_time_factor 0.01: a BV particle lives ~55 ms of simulated time, ~5 s on screen.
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
      density: 0.3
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

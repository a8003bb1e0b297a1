# Solid rocket motor reference case: thesis Table 3-1 (viscous Majdalani-Akiki mean flow).
#   ros2 run particle_sim particle_sim_node --ros-args --params-file msg_configs/srm_reference.yaml
#   particle-sim run --params msg_configs/srm_reference.yaml
#
# Gas density derived (gas.density: 0.0): nu = eps a U_w = 1.0e-4 m^2/s, rho_f = mu / nu
# = 0.3 kg/m^3 with mu = 3.0e-5 Pa s; particles rho_p = 500 rho_f = 150 kg/m^3.
# The bv.* values are unused in this chamber; they are given so that every SPEC §4 name is here.
particle_sim:
  ros__parameters:
    chamber: srm
    chamber_radius: 0.1
    length_ratio: 20.0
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
      diameter: 100.0e-6
      density_ratio: 500.0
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

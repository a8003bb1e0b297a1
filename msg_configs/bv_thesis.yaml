# Bidirectional vortex, as the thesis computed its trajectories (Figs. 5-4 to 5-9): Table 3-2
# reference values, the SRM gas (reading B, gas.density: 0.3 kg/m^3: the reading that reproduces
# the thesis's wall-impact thresholds, see REPRODUCTION.md), Stokes drag only (thesis §5.1: "we
# will only consider drag in subsequent analysis"), and "reaching the wall" at r/a = 0.99 (the
# no-slip layer of eq. 3.27 stops heavy particles just short of r = a). `make run` shows this case;
# msg_configs/bv_reference.yaml is the same gas with every force of chapter 2.
#   particle-sim run --params msg_configs/bv_thesis.yaml --request msg_configs/demo_requests/fig5-4_r0.1.yaml --until-done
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
      drag_law: stokes
      faxen: false
      virtual_mass: false
      pressure_gradient: false
      saffman: false
      gravity: false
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
    wall_radius_ratio: 0.99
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

# A sweep of the bidirectional vortex (SPEC §6): kappa x start radius, drag only, the SRM gas
# (reading B of REPRODUCTION.md), "reaching the wall" at r/a = 0.99 as in the thesis's studies.
#   particle-sim sweep msg_configs/sweeps/bv_kappa_start.yaml --out runs/bv_sweep
#   particle-sim threshold msg_configs/sweeps/bv_kappa_start.yaml --out runs/bv_threshold
params: msg_configs/bv_reference.yaml
set:
  gas.density: 0.3
  wall_radius_ratio: 0.99
  tolerance: 1.0e-6
  forces: {faxen: false, virtual_mass: false, pressure_gradient: false, saffman: false,
           gravity: false}
grid:
  bv.kappa: [0.01, 0.05, 0.1]
  request.position.r: [0.1, 0.9]
request:
  count: 1000
  position: {r: 0.1, theta: 0.0, z: 0.001}
  diameter: {min: 1.0e-6, max: 50.0e-6}
until_done: true
max_duration: 0.4      # s: 200 flow times a/U, the studies' horizon
seed: 0
threshold: {min: 1.0e-6, max: 100.0e-6, precision: 0.1e-6}

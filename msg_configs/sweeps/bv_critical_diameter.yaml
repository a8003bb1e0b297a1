# The thesis's question for the BV reference case (Figs 5-5..5-7): the smallest particle reaching
# the wall, from start radii r/a = 0.1 and 0.9 at kappa = 0.05, with the SRM gas
# (rho_f = 0.3 kg/m^3, reading B of REPRODUCTION.md), drag only, "the wall" at r/a = 0.99 and
# the reference tolerance (1e-9; 1e-8 gave the same brackets), over the studies' horizon of 200 flow times a/U (0.4 s).
#   particle-sim threshold msg_configs/sweeps/bv_critical_diameter.yaml --out runs/critical
params: msg_configs/bv_reference.yaml
set:
  gas.density: 0.3
  wall_radius_ratio: 0.99
  forces: {faxen: false, virtual_mass: false, pressure_gradient: false, saffman: false,
           gravity: false}
grid:
  bv.kappa: [0.05]
  request.position.r: [0.1, 0.9]
request:
  position: {r: 0.1, theta: 0.0, z: 0.001}
  velocity: fluid
until_done: true
max_duration: 0.4
seed: 0
threshold: {min: 1.0e-6, max: 100.0e-6, precision: 0.1e-6}

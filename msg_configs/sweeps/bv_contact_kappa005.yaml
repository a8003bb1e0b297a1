# Critical diameters of the BV reference case (kappa = 0.05, as bv_critical_diameter.yaml: SRM
# gas rho_f = 0.3 kg/m^3, drag only, "the wall" at r/a = 0.99, tolerance 1e-9) from r/a = 0.1
# and 0.9, under centre contact (the thesis: the centre reaches r = 0.99 a) and surface contact
# (the surface does: centre at 0.99 a - D/2; the headwall at z = D/2), over 200 flow times a/U
# (0.4 s, the studies' horizon). REPRODUCTION.md gives the results and the observation time.
#   particle-sim threshold msg_configs/sweeps/bv_contact_kappa005.yaml --out runs/contact
params: msg_configs/bv_reference.yaml
set:
  gas.density: 0.3
  wall_radius_ratio: 0.99
  forces: {faxen: false, virtual_mass: false, pressure_gradient: false, saffman: false,
           gravity: false}
grid:
  walls.contact: [centre, surface]
  request.position.r: [0.1, 0.9]
request:
  count: 1000
  position: {r: 0.1, theta: 0.0, z: 0.001}
  diameter: {min: 1.0e-6, max: 50.0e-6}
  velocity: fluid
until_done: true
max_duration: 0.4
seed: 0
threshold: {min: 1.0e-6, max: 100.0e-6, precision: 0.1e-6}

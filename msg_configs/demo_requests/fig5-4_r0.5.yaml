# Thesis Fig. 5-4 (bidirectional vortex): 1, 25 and 50 um particles released from r/a = 0.5
# just above the headwall (z/a = 0.001), moving with the gas.
count: 3
position: {r: 0.5, theta: 0.0, z: 0.001}
diameter: [1.0e-6, 25.0e-6, 50.0e-6]
velocity: fluid
label: fig5-4 r/a=0.5

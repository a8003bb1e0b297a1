# A spread of sizes, log-uniform 1-50 um, released over the headwall (r/a 0.1..0.9, all around).
count: 200
position: {r: 0.5, theta: 0.0, z: 0.001}
spread: {r: 0.8, theta: 6.283, z: 0.0}
diameter: {min: 1.0e-6, max: 50.0e-6, distribution: log-uniform}
velocity: fluid
label: size spread

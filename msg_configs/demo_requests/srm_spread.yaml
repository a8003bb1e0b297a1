# A 10-200 um log-uniform spread over the SRM reference chamber (L = 20 a): 100 particles from
# r/a = 0.05..0.95 and z/a = 0.5..9.5, moving with the gas (the SRM screenshot in README).
count: 100
position: {r: 0.5, theta: 0.0, z: 5.0}
spread: {r: 0.45, theta: 6.283, z: 9.0}
diameter: {min: 10.0e-6, max: 200.0e-6, distribution: log-uniform}
label: srm-spread

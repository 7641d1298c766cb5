# Lorenz (1963): the convection model whose attractor is the butterfly, with the
# settings of Sakov, Oliver & Bertino (2012) as DAPPER reproduces them
# (dapper/mods/Lorenz63/sakov2012.py): every state read with R = 2·I, no process
# noise. experiments/lorenz63.yaml reads all three every 25 steps of 0.01.
kind: model
name: lorenz63
description: Lorenz-63, sigma 10, rho 28, beta 8/3, all three states read with variance 2.
states: [x, y, z]
parameters: { sigma: 10.0, rho: 28.0, beta: 2.6666666666666665 }
dynamics:
  x: sigma*(y - x)
  y: rho*x - y - x*z
  z: x*y - beta*z
# One RK4 step per filter step for the truth and for the filters (DAPPER's `with_rk4`).
discretisation: { truth: rk4, truth_substeps: 1, filter: rk4, filter_substeps: 1 }
sensors:
  x_read: { measure: x, sigma: 1.4142135623730951 }
  y_read: { measure: y, sigma: 1.4142135623730951 }
  z_read: { measure: z, sigma: 1.4142135623730951 }
process_noise: none
prior: { mean: [1.509, -1.531, 25.46], std: [1.4142135623730951, 1.4142135623730951, 1.4142135623730951] }
focus: x
phase: [x, z]

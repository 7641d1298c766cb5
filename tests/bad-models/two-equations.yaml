# expect: dynamics.x[0]: a second equation for `x_0`: every state has exactly one
kind: model
name: ring
states: { x: { count: 4 } }
parameters: { F: 8.0 }
dynamics:
  x[i]: (x[i+1] - x[i-2])*x[i-1] - x[i] + F
  x[0]: F
sensors:
  x0: { measure: "x[0]", sigma: 1.0 }
process_noise: none
prior: { mean: [8, 8, 8, 8], std: [1, 1, 1, 1] }

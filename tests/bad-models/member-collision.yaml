# expect: `x_0` is defined twice (in states and in states (a family's members)): rename one
kind: model
name: ring
states: { x_0: {}, x: { count: 4 } }
parameters: { F: 8.0 }
dynamics:
  x_0: F
  x[i]: (x[i+1] - x[i-2])*x[i-1] - x[i] + F
sensors:
  x0: { measure: "x[0]", sigma: 1.0 }
process_noise: none
prior: { mean: [8, 8, 8, 8, 8], std: [1, 1, 1, 1, 1] }

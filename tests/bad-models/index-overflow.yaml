# expect: the index overflows
kind: model
name: ring
states: { x: { count: 4 } }
parameters: { F: 8.0 }
dynamics:
  x[i]: (x[i+1] - x[i-2])*x[i-1] - x[i*999999999*999999999*999999999] + F
sensors:
  x0: { measure: "x[0]", sigma: 1.0 }
process_noise: none
prior: { mean: [8, 8, 8, 8], std: [1, 1, 1, 1] }

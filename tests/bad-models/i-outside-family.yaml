# expect: sensors.x0.measure: `i` is only defined in a family's equation (`x[i]: …`)
kind: model
name: ring
states: { x: { count: 4 } }
parameters: { F: 8.0 }
dynamics:
  x[i]: (x[i+1] - x[i-2])*x[i-1] - x[i] + F
sensors:
  x0: { measure: "x[i]", sigma: 1.0 }
process_noise: none
prior: { mean: [8, 8, 8, 8], std: [1, 1, 1, 1] }

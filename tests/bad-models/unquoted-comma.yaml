# expect: sensors.bearing: unknown field `lx-x) - heading`
# expect: an expression with a comma inside `{ … }` must be quoted
kind: model
name: unicycle
states: [x, y, heading]
inputs: { v: {}, turn: {} }
parameters: { lx: 6.0, ly: 4.0 }
dynamics: { x: v*cos(heading), y: v*sin(heading), heading: turn }
sensors:
  bearing: { measure: atan2(ly-y, lx-x) - heading, sigma: 0.02 }
process_noise: none
prior: { mean: [0, 0, 0], std: [0.1, 0.1, 0.05] }

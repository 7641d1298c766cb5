# expect: inputs.cmd_v: `cmd_v`: with several inputs the columns are `u_<input>` and `u_cmd_<input>`
kind: model
name: clash
states: [x, y]
inputs: { v: {}, cmd_v: {} }
dynamics: { x: v, y: cmd_v }
sensors:
  x: { measure: x, sigma: 0.1 }
process_noise: none
prior: { mean: [0, 0], std: [1, 1] }

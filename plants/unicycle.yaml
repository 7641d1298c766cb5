# A robot driving in the plane, ranging and bearing to a landmark at (lx, ly):
# a system estlab has no Rust plant for (docs/plants/model-files.md).
kind: model
name: unicycle
description: A robot driving in the plane, ranging and bearing to a landmark.
states:
  x: { unit: m }
  y: { unit: m }
  heading: { unit: rad }
inputs:
  v:    { min: -1.0, max: 1.0, unit: m/s }
  turn: { min: -2.0, max: 2.0, unit: rad/s }
parameters: { lx: 6.0, ly: 4.0 }
dynamics:
  x: v*cos(heading)
  y: v*sin(heading)
  heading: turn
discretisation: { truth: rk4, truth_substeps: 10, filter: euler, filter_substeps: 1 }
sensors:
  range:   { measure: sqrt((x-lx)^2 + (y-ly)^2), sigma: 0.05, rate_hz: 10, unit: m }
  bearing: { measure: "atan2(ly-y, lx-x) - heading", sigma: 0.02, rate_hz: 10, unit: rad }
process_noise:
  diagonal: { x: 1.0e-4, y: 1.0e-4, heading: 1.0e-5 }
prior: { mean: [0, 0, 0], std: [0.1, 0.1, 0.05] }
controller:
  open_loop: { v: 0.5 + 0.2*sin(0.5*t), turn: 0.3*cos(0.2*t) }
sketch:
  segments:
    - [[x, y], [x + 0.3*cos(heading), y + 0.3*sin(heading)]]
    - [[lx - 0.1, ly], [lx + 0.1, ly]]
    - [[lx, ly - 0.1], [lx, ly + 0.1]]
focus: heading
phase: [x, y]

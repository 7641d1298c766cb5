# expect: letkf-not-a-ring.yaml:16:7: estimators[0].name: `letkf` needs every reading to measure one state of a ring of states
description: the LETKF on a plant whose reading is an expression of the state, not one state
plant:
  kind: model
  name: ranged
  description: A point drifting on a line, ranged from a beacon.
  states: [x, y]
  inputs: { push: { min: -1, max: 1 } }
  dynamics: { x: "0.1 + push", y: "-0.05" }
  discretisation: { truth: rk4, truth_substeps: 1, filter: euler, filter_substeps: 1 }
  sensors:
    range: { measure: sqrt(x^2 + y^2 + 1), sigma: 0.1, rate_hz: 10 }
  process_noise: { diagonal: { x: 1.0e-4, y: 1.0e-4 } }
  prior: { mean: [1, 1], std: [0.1, 0.1] }
estimators:
  - { name: letkf, members: 5 }
scenarios:
  - name: a

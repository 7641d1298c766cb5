# A system with no built-in Rust plant, written as equations: plants/unicycle.yaml.
description: >-
  A unicycle robot ranging and bearing to one landmark (plants/unicycle.yaml, a model
  file): which estimator tracks its heading, nobody measures directly, when the heading
  is knocked by 0.3 rad or the landmark is 0.2 m from where the filters believe?
runs: 100
plant: { file: ../plants/unicycle.yaml }
estimators: [ekf-analytic, ekf-fd, iekf, ukf, ckf, sr-ukf, enkf, pf]
scenarios:
  - name: nominal
    description: The robot drives its open-loop arc; the filters know the model exactly.
  - name: heading-kick
    description: The true heading jumps by +0.3 rad at t = 5 s, unannounced.
    events:
      - kick: { t: 5.0, delta_heading: 0.3 }
  - name: landmark-offset
    description: The landmark is truly at lx = 6.2 m; the filters believe 6.0 m.
    events:
      - model_mismatch: { parameters: { lx: 6.2 } }

description: >-
  A large initial angle that drives the torque motor into its ±15 N·m limit for the
  first second: the filters must be fed the clipped torque, not the commanded one.
runs: 100
scenarios:
  - name: saturation
    description: Prior mean θ = 0.8 rad, so u = −Kp·θ̂ saturates at −15 N·m at first.
    events:
      - initial: { mean: [0.8, 0.0], std: [0.05, 0.2] }

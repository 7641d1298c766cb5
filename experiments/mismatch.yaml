description: >-
  Model mismatch: the real pendulum is longer, heavier and more damped than the
  filters believe, with the kick at t = 6 s.
runs: 100
scenarios:
  - name: mismatch
    description: True L = 1.2 m, m = 1.3 kg, b = 0.3 1/s; filters keep the defaults.
    events:
      - model_mismatch: { length: 1.2, mass: 1.3, damping: 0.3 }
      - kick: { t: 6.0, delta_omega: 2.2 }

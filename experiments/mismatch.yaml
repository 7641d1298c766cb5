description: >-
  Model mismatch: the real pendulum is 10 % longer, 10 % heavier and twice as
  damped as the filters believe, with the kick at t = 6 s.
runs: 100
scenarios:
  - name: mismatch
    description: True L = 1.1 m, m = 1.1 kg, b = 0.2 1/s; filters keep the defaults.
    events:
      - model_mismatch: { length: 1.1, mass: 1.1, damping: 0.2 }
      - kick: { t: 6.0, delta_omega: 2.2 }

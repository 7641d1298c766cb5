# The kick with the angle read at 2 Hz instead of 10: 25 predictions between
# readings, so the filters' model and its linearisation carry the estimate.
description: >-
  The +2.2 rad/s kick at t = 6 s with the angle sensor at 2 Hz: with 0.5 s
  between readings, which estimator still reconstructs ω, and which stays honest?
runs: 100
estimators: [ekf-analytic, ukf, ckf, iekf, enkf, pf, naive-diff]
scenarios:
  - name: slow-kick
    description: +2.2 rad/s at t = 6 s; angle at 2 Hz.
    events:
      - kick: { t: 6.0, delta_omega: 2.2 }
      - sensor: { rate_hz: 2 }

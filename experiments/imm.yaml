# The interacting multiple model filter (imm, its defaults: a quiet EKF mode with
# the plain Q and a manoeuvre mode with many times it, docs/estimators.md, "imm")
# against the plain EKF on the kick of kick.yaml (same seeds, plant, noise and
# controller), the large kick of large-kick.yaml and the slow sensor of
# slow-sensor.yaml. Its defaults were chosen on the first scenario
# (tools/imm_tradeoff.py, data/imm-tradeoff.csv): a lower RMSE ω in the second
# after the kick and an honest covariance there, at almost no cost before it.
# At 2 Hz (slow-kick) the pendulum falls after the kick in almost every run
# (98 of 100 with the EKF, 97 with the IMM): that scenario compares a few runs.
description: >-
  The unannounced kick (+2.2 rad/s at t = 6 s, and +3.5 rad/s, and +2.2 rad/s with
  the angle at 2 Hz) through the IMM and the EKF it is built from: does switching
  to a manoeuvre mode see the kick sooner and stay honest, and what does it cost
  while nothing happens?
runs: 100
estimators: [ekf-analytic, imm]
baseline: ekf-analytic
scenarios:
  - name: kick
    description: +2.2 rad/s added to the true ω at t = 6 s.
    events:
      - kick: { t: 6.0, delta_omega: 2.2 }
  - name: large-kick
    description: +3.5 rad/s added to the true ω at t = 6 s.
    events:
      - kick: { t: 6.0, delta_omega: 3.5 }
  - name: slow-kick
    description: +2.2 rad/s at t = 6 s; angle at 2 Hz.
    events:
      - kick: { t: 6.0, delta_omega: 2.2 }
      - sensor: { rate_hz: 2 }

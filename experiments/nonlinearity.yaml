# Where does a sigma-point or particle filter start to pay off over the EKF?
# The kick's size (0.5 to 4 rad/s) against the angle sensor's rate (10 to 2 Hz):
# one scenario swept over both (twelve cells), every estimator paired against
# the EKF on the same runs (paired.csv and paired_rmse_omega.svg: the RMSE ω
# ratio with its 95 % CI; the verdict's "Across the 12 scenarios").
description: >-
  The unannounced kick from 0.5 to 4 rad/s at t = 6 s, the angle read at 10, 5 or
  2 Hz: the paired RMSE ω of UKF, CKF, IEKF and the particle filter against the
  EKF's, per cell, shows where (if anywhere) nonlinearity makes them differ.
runs: 100
estimators: [ekf-analytic, ukf, ckf, iekf, pf]
scenarios:
  - name: kick
    description: The kick at t = 6 s, the angle at the swept rate.
    events:
      - kick: { t: 6.0, delta_omega: 2.2 }
      - sensor: { rate_hz: 10 }
    sweep:
      events[0].kick.delta_omega: [0.5, 1, 2, 4]
      events[1].sensor.rate_hz: [10, 5, 2]

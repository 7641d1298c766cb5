# Where does a sigma-point or particle filter start to pay off over the EKF?
# The kick's size (0.5 to 4 rad/s) against the angle sensor's rate (10 to 2 Hz):
# twelve scenarios, written out (one per cell), every estimator paired against
# the EKF on the same runs (paired.csv: RMSE ω difference with its 95 % CI).
description: >-
  The unannounced kick from 0.5 to 4 rad/s at t = 6 s, the angle read at 10, 5 or
  2 Hz: the paired RMSE ω of UKF, CKF, IEKF and the particle filter against the
  EKF's, per cell, shows where (if anywhere) nonlinearity makes them differ.
runs: 100
estimators: [ekf-analytic, ukf, ckf, iekf, pf]
scenarios:
  - name: kick0p5-10hz
    description: +0.5 rad/s at t = 6 s, angle at 10 Hz.
    events:
      - kick: { t: 6.0, delta_omega: 0.5 }
  - name: kick0p5-5hz
    description: +0.5 rad/s at t = 6 s, angle at 5 Hz.
    events:
      - kick: { t: 6.0, delta_omega: 0.5 }
      - sensor: { rate_hz: 5 }
  - name: kick0p5-2hz
    description: +0.5 rad/s at t = 6 s, angle at 2 Hz.
    events:
      - kick: { t: 6.0, delta_omega: 0.5 }
      - sensor: { rate_hz: 2 }
  - name: kick1-10hz
    description: +1 rad/s at t = 6 s, angle at 10 Hz.
    events:
      - kick: { t: 6.0, delta_omega: 1 }
  - name: kick1-5hz
    description: +1 rad/s at t = 6 s, angle at 5 Hz.
    events:
      - kick: { t: 6.0, delta_omega: 1 }
      - sensor: { rate_hz: 5 }
  - name: kick1-2hz
    description: +1 rad/s at t = 6 s, angle at 2 Hz.
    events:
      - kick: { t: 6.0, delta_omega: 1 }
      - sensor: { rate_hz: 2 }
  - name: kick2-10hz
    description: +2 rad/s at t = 6 s, angle at 10 Hz.
    events:
      - kick: { t: 6.0, delta_omega: 2 }
  - name: kick2-5hz
    description: +2 rad/s at t = 6 s, angle at 5 Hz.
    events:
      - kick: { t: 6.0, delta_omega: 2 }
      - sensor: { rate_hz: 5 }
  - name: kick2-2hz
    description: +2 rad/s at t = 6 s, angle at 2 Hz.
    events:
      - kick: { t: 6.0, delta_omega: 2 }
      - sensor: { rate_hz: 2 }
  - name: kick4-10hz
    description: +4 rad/s at t = 6 s, angle at 10 Hz.
    events:
      - kick: { t: 6.0, delta_omega: 4 }
  - name: kick4-5hz
    description: +4 rad/s at t = 6 s, angle at 5 Hz.
    events:
      - kick: { t: 6.0, delta_omega: 4 }
      - sensor: { rate_hz: 5 }
  - name: kick4-2hz
    description: +4 rad/s at t = 6 s, angle at 2 Hz.
    events:
      - kick: { t: 6.0, delta_omega: 4 }
      - sensor: { rate_hz: 2 }

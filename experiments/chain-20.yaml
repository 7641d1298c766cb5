# The 20-state case: ten coupled inverted pendulums, each with its own motor and
# angle sensor. Here the faer filters run in the pipeline beside nalgebra's.
description: >-
  A chain of 10 inverted pendulums coupled by springs (k = 2 1/s²), each balanced
  by its own PD motor on its estimate, every angle measured at 10 Hz (σ 0.06 rad):
  do the faer and nalgebra EKFs give the same answer at 20 states, what does the
  UKF add, and what does naive differencing cost, when the first pendulum is
  kicked by +2.2 rad/s at t = 6 s?
runs: 100
plant: { kind: chain, pendulums: 10, filter_model: rk4 }
filter: { q_scale: 1 }
estimators:
  - ekf-analytic
  - ekf-faer
  # κ = 0: the default κ = 3 − n gives a negative centre weight at n = 20.
  - { name: ukf-faer, kappa: 0 }
  - naive-diff
baseline: ekf-faer
reference: naive-diff
scenarios:
  - name: kick
    description: +2.2 rad/s added to the true ω₀ of the first pendulum at t = 6 s.
    events:
      - kick: { t: 6.0, delta_omega_0: 2.2 }

# The 64-state case: 32 coupled inverted pendulums. At this size faer's blocked
# kernels pay off (reports/bench/README.md), so the filters are the faer ones.
description: >-
  A chain of 32 inverted pendulums coupled by springs (k = 2 1/s²), each balanced
  by its own PD motor on its estimate, every angle measured at 10 Hz (σ 0.06 rad):
  the 64-state case, run end to end on faer, with the first pendulum kicked by
  +2.2 rad/s at t = 6 s.
runs: 50
plant: { kind: chain, pendulums: 32, filter_model: rk4 }
filter: { q_scale: 1 }
estimators:
  - ekf-faer
  - { name: ukf-faer, kappa: 0 }
  - naive-diff
baseline: ekf-faer
reference: naive-diff
scenarios:
  - name: kick
    description: +2.2 rad/s added to the true ω₀ of the first pendulum at t = 6 s.
    events:
      - kick: { t: 6.0, delta_omega_0: 2.2 }

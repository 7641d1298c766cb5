# The IMM on the second plant: the cart-pole of cart-pole-kick.yaml (same plant,
# filters' model, noise, controller and seeds), its pole kicked by +1 rad/s and by
# +2 rad/s at t = 6 s, through `imm` with its defaults (two ekf-analytic modes,
# q_scale 0.5 and 100 of the filters' Q, calibrated on the pendulum's kick,
# docs/estimators.md, "imm") and the EKF it is built from. Nothing here was tuned
# for the cart-pole: does the pendulum's IMM carry over?
description: >-
  The cart-pole's pole kicked by +1 and +2 rad/s at t = 6 s through the IMM with
  the pendulum's defaults and the EKF it is built from: does switching see the
  kick sooner on a second plant, and what does it cost while nothing happens?
runs: 100
plant: { kind: cart-pole, filter_model: rk4 }
filter: { q_scale: 1 }
estimators: [ekf-analytic, imm]
baseline: ekf-analytic
scenarios:
  - name: kick
    description: +1 rad/s added to the true pole rate ω at t = 6 s.
    events:
      - kick: { t: 6.0, delta_omega: 1.0 }
  - name: large-kick
    description: +2 rad/s added to the true pole rate ω at t = 6 s.
    events:
      - kick: { t: 6.0, delta_omega: 2.0 }

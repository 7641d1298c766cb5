# The cart-pole: a second plant, run through the same lab.
description: >-
  A cart-pole balanced by LQR on its estimate, cart position (σ 5 mm) and pole
  angle (σ 0.06 rad) measured at 10 Hz, filters told the true Q (q_scale 1): which
  estimator reconstructs the pole's rate, and does each stay consistent when the
  pole is kicked by +1 rad/s at t = 6 s?
runs: 100
# The filters' model is RK4 (one substep), not the plant's default explicit Euler:
# Euler's discretisation error on the unstable pole (≈ 4 1/s) is unmodelled noise
# that makes every filter overconfident at q_scale 1 (nominal ANEES 4.68 against
# the band [3.46, 4.57], in band on 40 % of the steps); with RK4 it is 3.95, 94 %.
# crates/tables/tests/cart_pole.rs checks both.
plant: { kind: cart-pole, filter_model: rk4 }
filter: { q_scale: 1 }
baseline: ekf-analytic
reference: naive-diff
scenarios:
  - name: nominal
    description: No events; the consistency check (ANEES in its χ²(4N)/N band).
  - name: kick
    description: +1 rad/s added to the true pole rate ω at t = 6 s.
    events:
      - kick: { t: 6.0, delta_omega: 1.0 }

description: >-
  The tuning trade-off: the filters' q_scale (Q = q_scale·Q_true) swept from 0.25
  to 16 on the kick scenario. Small Q trusts the model and is slow to see the kick;
  large Q follows the noise. Consistency (ANEES in its χ² band) picks the middle.
runs: 100
# Paired comparisons against the filter told the true Q.
baseline: ekf-analytic@q1
sweep:
  q_scale: [0.25, 0.5, 1, 2, 4, 8, 16]
scenarios:
  - name: kick
    description: +2.2 rad/s added to the true ω at t = 6 s.
    events:
      - kick: { t: 6.0, delta_omega: 2.2 }

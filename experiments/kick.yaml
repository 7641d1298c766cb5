# The seed experiment: a velocity kick the filters are not told about.
description: >-
  A +2.2 rad/s velocity kick at t = 6 s, unannounced to the filters: how fast does
  each estimator see it, and does its uncertainty stay honest while it recovers?
runs: 100
scenarios:
  - name: kick
    description: +2.2 rad/s added to the true ω at t = 6 s.
    events:
      - kick: { t: 6.0, delta_omega: 2.2 }

description: >-
  A kick large enough to strain the EKF's linearisation: +5 rad/s at t = 6 s drives
  θ far from upright, where cos θ — and so F — changes within one sensor period.
runs: 100
scenarios:
  - name: large-kick
    description: +5 rad/s added to the true ω at t = 6 s.
    events:
      - kick: { t: 6.0, delta_omega: 5.0 }

description: >-
  A kick large enough to strain the EKF's linearisation and the actuator: +3.5 rad/s
  at t = 6 s swings θ far from upright, where cos θ — and so F — changes within one
  sensor period, and the ±15 N·m motor can only just catch the pendulum.
runs: 100
scenarios:
  - name: large-kick
    description: +3.5 rad/s added to the true ω at t = 6 s.
    events:
      - kick: { t: 6.0, delta_omega: 3.5 }

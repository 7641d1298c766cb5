description: >-
  Sensor dropouts: half a second without a reading in the quiet part of the run,
  and a dropout that hides the first 0.3 s after the kick. The plant is unstable
  (λ = √(g/L) ≈ 3.1 1/s), so an open-loop prediction error grows ×e^(λ·T) in a
  blind window of T seconds.
runs: 100
scenarios:
  - name: dropout
    description: No measurement for 3.0 s ≤ t < 3.5 s.
    events:
      - dropout: { start: 3.0, end: 3.5 }
  - name: dropout-kick
    description: The kick at t = 6 s arrives while the sensor is blind until 6.3 s.
    events:
      - kick: { t: 6.0, delta_omega: 2.2 }
      - dropout: { start: 5.9, end: 6.3 }

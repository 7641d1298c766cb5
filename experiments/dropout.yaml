description: >-
  Sensor dropouts: 1.5 s without a reading in the quiet part of the run, and a
  dropout that hides the first half second after the kick.
runs: 100
scenarios:
  - name: dropout
    description: No measurement for 3.0 s ≤ t < 4.5 s.
    events:
      - dropout: { start: 3.0, end: 4.5 }
  - name: dropout-kick
    description: The kick at t = 6 s arrives while the sensor is blind until 6.5 s.
    events:
      - kick: { t: 6.0, delta_omega: 2.2 }
      - dropout: { start: 5.9, end: 6.5 }

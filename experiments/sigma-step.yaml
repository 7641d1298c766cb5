# For the adaptive filters: the angle sensor's noise doubles at t = 6 s and the
# filters are not told.
description: >-
  The angle sensor's σ doubles from 0.06 to 0.12 rad at t = 6 s, unannounced: do
  the adaptive filters (Sage–Husa, Akhlaghi) bring their NIS back into its χ²
  band while the fixed-R filters stay outside, and what does it cost in ω?
runs: 100
duration_s: 20
filter: { q_scale: 1 }
estimators: [ekf-analytic, ukf, ekf-sage-husa, ekf-akhlaghi]
scenarios:
  - name: sigma-step
    description: σ of the angle reading 0.06 rad until t = 6 s, 0.12 rad after.
    events:
      - sensor: { sigma: 0.12, from_t: 6.0 }

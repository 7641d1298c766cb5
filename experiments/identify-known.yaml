# Identification against a known truth (docs/identification.md): the real
# pendulum is 20 % longer and three times as damped as the filters' model.
#   estlab identify identify-known --params length,damping
# should find L = 1.2 m and b = 0.3 1/s within its 95 % intervals
# (tests/identify.rs checks it on this file).
description: >-
  The pendulum with length ×1.2 and damping ×3 against the filters' nominal
  model, balanced in closed loop: the data `estlab identify` must recover the
  truth from.
runs: 20
duration_s: 10.0
# The filters know the truth's noise (q_scale 1, not the pendulum's default 4):
# only the parameters are wrong. With Q four times too large the likelihood is
# misspecified, and the fit absorbs it into the damping (b ≈ 1.5 1/s).
filter: { q_scale: 1 }
estimators: [ekf-analytic]
scenarios:
  - name: mismatch
    description: True L = 1.2 m and b = 0.3 1/s; the filters start from L = 1 m, b = 0.1 1/s.
    events:
      - model_mismatch: { length: 1.2, damping: 0.3 }

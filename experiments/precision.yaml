# Where square roots pay off (#29): an angle sensor 2·10⁸ times more precise than
# the default (σ = 3e-10 rad) read at every 50 Hz step, from the default prior
# (σ_θ = 0.1 rad). The first update shrinks P_θθ from 0.01 rad² to ≈ R = 9e-20 rad²,
# a factor 1.1e17 > 1/ε: P⁺ = P⁻ − K·S·Kᵀ cancels to rounding noise in `ukf` and
# `ckf`, while the square-root filters' triangularisations do not
# (docs/estimators.md, "Where square roots pay off"). The filters' model is the
# truth's RK4 (10 substeps) and their Q the true one: at this precision the Euler
# model's error alone sends NEES past 1e6 within a few steps.
description: >-
  The angle read every 50 Hz step with σ = 3e-10 rad (q = 1e-9, 60 s): the first
  update shrinks P_θθ by 1e17, beyond double precision, so UKF and CKF lose positive
  definiteness at step 0 while SR-UKF, SR-CKF and SR-EKF run to the end with the
  same RMSE.
runs: 100
duration_s: 60
rates: { sensor_hz: 50 }
plant: { filter_model: rk4, filter_substeps: 10 }
noise: { q: 1.0e-9, sigma_z: 3.0e-10 }
filter: { q_scale: 1 }
estimators: [ukf, sr-ukf, ckf, sr-ckf, ekf-analytic, sr-ekf]
baseline: sr-ukf
scenarios:
  - name: precise
    description: No events; a σ = 3e-10 rad angle sensor at 50 Hz, q = 1e-9 rad²/s³.

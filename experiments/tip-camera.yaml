# A nonlinear sensor: a camera sees the pendulum's tip, z = [L·sin θ, L·cos θ]
# + N(0, 0.06² m²·I₂) at 10 Hz. Near upright ∂h/∂θ = [L·cos θ, −L·sin θ] makes
# the vertical coordinate informative only at second order: where the EKF's
# linearised update and the sigma-point, iterated and particle filters part.
description: >-
  The pendulum seen by a camera at its tip (two coordinates, σ 0.06 m, 10 Hz), kicked
  by +2.2 and +3.5 rad/s at t = 6 s: does a filter that handles the nonlinear reading
  (IEKF, UKF, CKF, PF, EnKF) reconstruct ω better than the EKF?
runs: 100
plant: { kind: pendulum-camera }
noise: { q: 0.05, sigma_c: 0.06 }
estimators: [ekf-analytic, iekf, ukf, ckf, enkf, pf]
scenarios:
  - name: camera-kick
    description: +2.2 rad/s added to the true ω at t = 6 s.
    events:
      - kick: { t: 6.0, delta_omega: 2.2 }
  - name: camera-large-kick
    description: +3.5 rad/s added to the true ω at t = 6 s.
    events:
      - kick: { t: 6.0, delta_omega: 3.5 }

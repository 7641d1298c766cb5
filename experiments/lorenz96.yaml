# A published benchmark: Lorenz-96, 40 states on a ring, F = 8, with the settings of
# Sakov & Oke (2008) as DAPPER 1.7.1 reproduces them (dapper/mods/Lorenz96/sakov2008.py):
# dt = 0.05, one RK4 step, no process noise, every state read every step with R = I,
# 1,000 readings of which the first 20 time units are a burn-in.
description: >-
  Lorenz-96 (plants/lorenz96.yaml), 40 states on a ring, every state read each 0.05
  time units with variance 1: do estlab's EKF, EnKFs and LETKF reach the analysis
  RMSE DAPPER publishes for these settings?
# 100 runs, as many as DAPPER's side-by-side has seeds (reports/bench/README.md):
# a few runs that lose the trajectory (the square-root EnKF of 24 members here, in DAPPER as in
# estlab) decide a mean of 10.
runs: 100
duration_s: 50
burn_in_s: 20
# DAPPER judges these filters by their error alone: a NEES, however large, ends no run.
divergence_nees: .inf
# Each estimator's wall time per observation cycle, into reports/<name>/timing.md.
timing: true
rates: { filter_hz: 20, sensor_hz: 20 }
plant: { file: ../plants/lorenz96.yaml }
estimators:
  - { name: ekf-analytic, inflation: 10 }
  - { name: sr-ekf, inflation: 10 }
  - { name: enkf, members: 40, inflation: 1.06 }
  - { name: etkf, members: 24, inflation: 1.013, rotate: true }
  - { name: letkf, members: 7, inflation: 1.04, rotate: true, radius: 4 }
scenarios:
  - name: sakov2008
    description: The free chaotic trajectory on the ring, from the prior N(e₀, 0.001·I).
published:
  source: >-
    Sakov & Oke (2008), Table 1, and Bocquet (2011) for the LETKF, as DAPPER 1.7.1
    reproduces them (dapper/mods/Lorenz96/sakov2008.py: ExtKF(infl=10),
    EnKF('PertObs', N=40, infl=1.06), EnKF('Sqrt', N=24, infl=1.013, rot=True),
    LETKF(N=7, rot=True, infl=1.04, loc_rad=4))
  metric: rmse_state_a
  values: { sr-ekf: 0.24, enkf: 0.22, etkf: 0.18, letkf: 0.22 }

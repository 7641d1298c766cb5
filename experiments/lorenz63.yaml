# A published benchmark: Lorenz-63 with the settings of Sakov, Oliver & Bertino
# (2012), Table 1, as DAPPER 1.7.1 reproduces them (dapper/mods/Lorenz63/sakov2012.py):
# dt = 0.01, one RK4 step per dt, no process noise, x, y and z read every 25 steps
# (every 0.25) with R = 2·I, 1,000 readings of which the first 16 time units are a
# burn-in. `published:` holds DAPPER's expected analysis RMSE for each setting.
description: >-
  Lorenz-63 (plants/lorenz63.yaml), all three states read every 0.25 time units with
  variance 2: do estlab's EKF, square-root and stochastic EnKFs and particle filter
  reach the analysis RMSE DAPPER publishes for these settings?
# 100 runs, as many as DAPPER's side-by-side has seeds (reports/bench/README.md):
# a few runs that lose the trajectory (the particle filter here, in DAPPER as in
# estlab) decide a mean of 10.
runs: 100
duration_s: 250
burn_in_s: 16
# DAPPER judges these filters by their error alone: a NEES, however large, ends no run.
divergence_nees: .inf
# Each estimator's wall time per observation cycle, into reports/<name>/timing.md.
timing: true
rates: { filter_hz: 100, sensor_hz: 4 }
plant: { file: ../plants/lorenz63.yaml }
estimators:
  - { name: ekf-analytic, inflation: 180 }
  - { name: sr-ekf, inflation: 180 }
  - { name: etkf, members: 10, inflation: 1.02, rotate: true }
  - { name: enkf, members: 100, inflation: 1.01 }
  - { name: pf, particles: 800, scheme: bootstrap, ner: 0.2, reg: 0.9 }
scenarios:
  - name: sakov2012
    description: The free chaotic trajectory, from the prior N([1.509, −1.531, 25.46], 2·I).
published:
  source: >-
    Sakov, Oliver & Bertino (2012), Table 1, as DAPPER 1.7.1 reproduces it
    (dapper/mods/Lorenz63/sakov2012.py: ExtKF(infl=180), EnKF('Sqrt', N=10, infl=1.02,
    rot=True), EnKF('PertObs', N=100, infl=1.01), PartFilt(N=800, reg=0.9, NER=0.2))
  metric: rmse_state_a
  values: { sr-ekf: 0.92, etkf: 0.60, enkf: 0.56, pf: 0.28 }

# expect: prior-cov-shape.yaml:4:3: prior.cov: is not a 2 × 2 matrix (one row per state)
description: a prior covariance whose second row is short
prior:
  cov: [[0.01, 0.0], [0.25]]
scenarios:
  - name: a

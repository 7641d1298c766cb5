# expect: prior-std-and-cov.yaml:3:1: prior: give either `std` or `cov`, not both
description: a prior given both as standard deviations and as a covariance
prior:
  std: [0.1, 0.5]
  cov: [[0.01, 0.0], [0.0, 0.25]]
scenarios:
  - name: a

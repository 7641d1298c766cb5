# expect: prior-not-pd.yaml:4:3: prior.cov: [[1.0, 2.0], [2.0, 1.0]] is not a symmetric positive-definite covariance
description: indefinite prior covariance
prior:
  cov: [[1.0, 2.0], [2.0, 1.0]]
scenarios:
  - name: a

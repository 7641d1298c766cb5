# expect: ukf-lambda.yaml:5:5: estimators[0].kappa: invalid estimator parameter: UKF needs n + λ = α²(n + κ) > 0, got -0.5
description: UKF parameters with n + lambda <= 0
estimators:
  - name: ukf
    kappa: -2.5
scenarios:
  - name: a

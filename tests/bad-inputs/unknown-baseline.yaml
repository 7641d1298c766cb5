# expect: unknown-baseline.yaml:3:1: baseline: `ekf` is not an estimator label of this experiment (labels: ekf-analytic, ukf)
description: a baseline that is not one of the estimators
baseline: ekf
estimators: [ekf-analytic, ukf]
scenarios:
  - name: a

# expect: empty-estimators.yaml:3:1: estimators: is empty: list at least one of ekf-analytic, ekf-fd, ukf, naive-diff
description: no estimators
estimators: []
scenarios:
  - name: a

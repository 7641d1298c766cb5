# expect: unknown-reference.yaml:3:1: reference: `naive` is not an estimator label of this experiment (labels: ukf, naive-diff)
description: a reference that is not one of the estimators
reference: naive
estimators: [ukf, naive-diff]
scenarios:
  - name: a

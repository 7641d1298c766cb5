# expect: unsafe-label.yaml:5:5: estimators[0].label: `Fast UKF` is not allowed: use lower-case letters, digits, `-`, `_`, `.`, `@`
description: an estimator label that cannot name a file
estimators:
  - name: ukf
    label: Fast UKF
scenarios:
  - name: a

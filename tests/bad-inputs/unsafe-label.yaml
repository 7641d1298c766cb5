# expect: unsafe-label.yaml:5:5: estimators[0].label: `Fast UKF` is not allowed (it names files): use lower-case letters, digits, `-`, `_`, `.` and `@`, at most 64 characters, not starting with `.` and without `..`
description: an estimator label that cannot name a file
estimators:
  - name: ukf
    label: Fast UKF
scenarios:
  - name: a

# expect: sweep-unsafe-label.yaml:7:5: estimators[1].label: `Fast UKF@q1` is not allowed (it names files): use lower-case letters, digits, `-`, `_`, `.` and `@`, at most 64 characters, not starting with `.` and without `..`
# problems: 1
description: An unsafe label on the second estimator of a sweep, reported at its own entry, once.
estimators:
  - name: ekf-analytic
  - name: ukf
    label: Fast UKF
sweep: { q_scale: [1, 4] }
scenarios:
  - name: a

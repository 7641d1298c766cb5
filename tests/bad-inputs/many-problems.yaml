# expect: many-problems.yaml:5:1: runs: 0 is not allowed: at least 1 run is required
# expect: many-problems.yaml:7:3: rates.sensor_hz: 7 Hz does not divide the filter rate of 50 Hz
# expect: many-problems.yaml:9:5: estimators[0].name: unknown estimator `ekf`
description: several problems, all reported at once
runs: 0
rates:
  sensor_hz: 7
estimators:
  - name: ekf
scenarios:
  - name: a

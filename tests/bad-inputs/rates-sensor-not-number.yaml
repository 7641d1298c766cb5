# expect: rates-sensor-not-number.yaml:5:5: rates.sensors.theta: is not a number (Hz)
description: a per-sensor rate that is not a number
rates:
  sensors:
    theta: fast
scenarios:
  - name: a

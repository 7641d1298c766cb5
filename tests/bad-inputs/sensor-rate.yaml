# expect: sensor-rate.yaml:4:3: rates.sensor_hz: 7 Hz does not divide the filter rate of 50 Hz
description: sensor rate that is not a divisor
rates:
  sensor_hz: 7
scenarios:
  - name: a

# expect: rate-without-whole-divisor.yaml:6:3: rates.sensor_hz: 0.3 Hz does not divide the filter rate of 0.5 Hz (allowed: 0.5/k Hz for a whole k ≥ 1, e.g. 0.5, 0.25, 0.16666666666666666)
# problems: 1
description: A filter rate with no whole divisor, and a sensor rate that does not divide it.
rates:
  filter_hz: 0.5
  sensor_hz: 0.3
scenarios:
  - name: quiet

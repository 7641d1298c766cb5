# expect: sensor-from-t-outside.yaml:6:32: scenarios[0].events[0].sensor.from_t: 12 s is outside the run: allowed 0 < t < duration_s = 10 s
description: a sensor change after the end of the run
scenarios:
  - name: a
    events:
      - sensor: { sigma: 0.12, from_t: 12.0 }

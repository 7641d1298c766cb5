# expect: sensor-change-rate.yaml:7:26: scenarios[0].events[0].sensor.rate_hz: cannot change during a run: give `rate_hz` in a sensor event without `from_t`
description: a sensor that would change its rate mid-run
scenarios:
  - name: a
    events:
      - sensor:
          { sigma: 0.12, rate_hz: 5, from_t: 6.0 }

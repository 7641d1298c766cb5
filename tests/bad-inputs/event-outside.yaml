# expect: event-outside.yaml:6:17: scenarios[0].events[0].kick.t: 12 s is outside the run: allowed 0 < t < duration_s = 10 s
description: a kick after the end of the run
scenarios:
  - name: late
    events:
      - kick: { t: 12.0, delta_omega: 2.2 }

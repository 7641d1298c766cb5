# expect: kick-no-state.yaml:6:9: scenarios[0].events[0].kick: names no state: add `delta_<state>` for one of theta, omega
description: a kick that changes no state
scenarios:
  - name: a
    events:
      - kick: { t: 6.0 }

# expect: kick-delta-not-number.yaml:7:25: scenarios[0].events[0].kick.delta_omega: is not a number
# problems: 1
description: A kick whose delta is text, one problem (not also "names no state").
scenarios:
  - name: kick
    events:
      - kick: { t: 1.5, delta_omega: big }

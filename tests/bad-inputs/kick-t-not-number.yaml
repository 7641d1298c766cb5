# expect: kick-t-not-number.yaml:7:17: scenarios[0].events[0].kick.t: is not a number
# problems: 1
description: A kick whose time is text, one problem (not also a missing `t`).
scenarios:
  - name: kick
    events:
      - kick: { t: soon, delta_omega: 2.2 }

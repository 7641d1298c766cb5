# expect: kick-missing-t.yaml:6:9: scenarios[0].events[0].kick: missing field `t` (s)
description: a kick that does not say when
scenarios:
  - name: a
    events:
      - kick: { delta_omega: 2.2 }

# expect: dropout-outside.yaml:6:9: scenarios[0].events[0].dropout: [8, 12) s is not a window inside the run: allowed 0 ≤ start < end ≤ duration_s = 10 s
description: a dropout that runs past the end of the run
scenarios:
  - name: blind
    events:
      - dropout: { start: 8.0, end: 12.0 }

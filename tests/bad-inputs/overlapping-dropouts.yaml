# expect: overlapping-dropouts.yaml:7:9: scenarios[0].events[1].dropout: [4, 6) s overlaps the dropout [3, 5) s of scenarios[0].events[0]: merge them into one window
description: two dropouts that overlap
scenarios:
  - name: blind
    events:
      - dropout: { start: 3.0, end: 5.0 }
      - dropout: { start: 4.0, end: 6.0 }

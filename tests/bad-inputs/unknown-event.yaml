# expect: unknown-event.yaml:6:9: scenarios[0].events[0]: unknown variant `kik`, allowed: `kick`, `dropout`, `model_mismatch`, `initial`, `sensor`
description: a misspelt event
scenarios:
  - name: a
    events:
      - kik: { t: 6.0, delta_omega: 2.2 }

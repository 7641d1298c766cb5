# expect: outlier-prob.yaml:6:19: scenarios[0].events[0].sensor.outlier_prob: 5 is not a probability: allowed 0 ≤ p ≤ 1
description: an outlier probability given in per cent
scenarios:
  - name: a
    events:
      - sensor: { outlier_prob: 5, outlier_sigma: 0.5 }

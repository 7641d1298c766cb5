# expect: outlier-sigma-required.yaml:6:9: scenarios[0].events[0].sensor.outlier_sigma: is required (> 0) when outlier_prob > 0
description: outliers without a size
scenarios:
  - name: a
    events:
      - sensor: { outlier_prob: 0.05 }

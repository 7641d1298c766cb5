# expect: nan-duration.yaml:3:1: duration_s: NaN s is not allowed: a positive finite number is required
description: NaN where a positive number is required
duration_s: .nan
scenarios:
  - name: a

# expect: negative-length.yaml:3:10: plant.length: -1 m is not allowed: a positive finite number is required
description: negative length
plant: { length: -1.0 }
scenarios:
  - name: a

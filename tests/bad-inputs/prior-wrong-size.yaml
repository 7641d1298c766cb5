# expect: prior-wrong-size.yaml:5:3: prior.mean: has 2 entries: the plant has 4 states
description: a pendulum's prior on the cart-pole
plant: { kind: cart-pole }
prior:
  mean: [0.1, 0.0]
scenarios:
  - name: a

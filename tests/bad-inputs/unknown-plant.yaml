# expect: unknown-plant.yaml:3:10: plant.kind: unknown plant `segway` (known: cart-pole, chain, dfki-pendulum, model, pendulum, pendulum-camera; or `file: <model file>`)
description: a plant estlab does not have
plant: { kind: segway }
scenarios:
  - name: a

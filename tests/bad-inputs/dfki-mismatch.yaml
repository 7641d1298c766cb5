# expect: dfki-mismatch.yaml:7:9: scenarios[0].events[0].model_mismatch: the DFKI rig has no model_mismatch: replay one of its logs instead
description: a model mismatch on the DFKI rig
plant: { kind: dfki-pendulum }
scenarios:
  - name: a
    events:
      - model_mismatch: { inertia: 0.07 }

# expect: sensor-needs-name.yaml:7:9: scenarios[0].events[0].sensor: this plant has 2 sensors: say which with `name` (one of pos, theta)
description: a sensor event that does not say which sensor
plant: { kind: cart-pole }
scenarios:
  - name: a
    events:
      - sensor: { sigma: 0.1 }

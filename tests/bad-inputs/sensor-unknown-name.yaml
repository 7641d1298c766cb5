# expect: sensor-unknown-name.yaml:7:19: scenarios[0].events[0].sensor.name: unknown sensor `vel` (sensors: pos, theta)
description: a sensor event for a sensor the cart-pole does not have
plant: { kind: cart-pole }
scenarios:
  - name: a
    events:
      - sensor: { name: vel, sigma: 0.1 }

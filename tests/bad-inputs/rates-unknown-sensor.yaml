# expect: rates-unknown-sensor.yaml:5:5: rates.sensors.omega: unknown sensor `omega` (sensors: theta)
description: a per-sensor rate for a sensor the pendulum does not have
rates:
  sensors:
    omega: 10
scenarios:
  - name: a

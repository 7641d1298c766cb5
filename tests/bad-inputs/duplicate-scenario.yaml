# expect: duplicate-scenario.yaml:5:5: scenarios[1].name: `kick` is used by two scenarios: names must be unique
description: two scenarios with the same name
scenarios:
  - name: kick
  - name: kick
    events:
      - kick: { t: 6.0, delta_omega: 2.2 }

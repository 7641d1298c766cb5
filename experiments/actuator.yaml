# Actuator models (docs/actuator.md): the kick through a motor that is not the
# ideal one the filters assume, and the same lag known to them.
description: >-
  The kick through an imperfect motor: an unmodelled 1.5 N·m dead zone (a tenth of the motor's range), a 20 %
  torque-gain error, and a 40 ms lag the filters ignore against the same lag
  modelled. Which estimators survive each, and at what cost?
runs: 100
scenarios:
  - name: kick
    description: The ideal actuator (the kick as it is), the reference.
    events:
      - kick: { t: 6.0, delta_omega: 2.2 }
  - name: dead-zone
    description: Commands below 1.5 N·m give no torque; the filters are not told.
    actuator: { dead_zone: 1.5, filters_know_actuator: false }
    events:
      - kick: { t: 6.0, delta_omega: 2.2 }
  - name: gain
    description: The motor gives 80 % of the commanded torque; the filters are not told.
    actuator: { gain: 0.8, filters_know_actuator: false }
    events:
      - kick: { t: 6.0, delta_omega: 2.2 }
  - name: lag-ignored
    description: A 40 ms first-order lag between command and torque; the filters predict with the command.
    actuator: { lag: 0.04, filters_know_actuator: false }
    events:
      - kick: { t: 6.0, delta_omega: 2.2 }
  - name: lag-modelled
    description: The same 40 ms lag, modelled; the filters predict with the lagged torque.
    actuator: { lag: 0.04 }
    events:
      - kick: { t: 6.0, delta_omega: 2.2 }

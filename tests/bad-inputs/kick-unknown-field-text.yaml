# expect: kick-unknown-field-text.yaml:7:43: scenarios[0].events[0].kick.note: unknown field `note`: a kick has `t` and `delta_<state>` for states theta, omega
# problems: 1
description: A kick with an unknown field whose value is text, reported as unknown, not as a non-number.
scenarios:
  - name: kick
    events:
      - kick: { t: 1.5, delta_omega: 2.2, note: big }

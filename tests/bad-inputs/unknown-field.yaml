# expect: unknown-field.yaml:3:1: unknown field `estimater`
description: typo in a field name
estimater: [ukf]
scenarios:
  - name: a

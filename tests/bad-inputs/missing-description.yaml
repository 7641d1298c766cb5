# expect: missing field `description`
runs: 3
scenarios:
  - name: a

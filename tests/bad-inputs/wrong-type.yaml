# expect: wrong-type.yaml:3:7: runs: invalid type: string "many", expected u64
description: wrong type
runs: many
scenarios:
  - name: a

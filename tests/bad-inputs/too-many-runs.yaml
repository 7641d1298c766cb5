# expect: too-many-runs.yaml:3:1: runs: 10000000 runs × 1 scenarios × 4 estimators × 500 steps = 20000000000 rows exceeds the limit of 100000000 rows
description: far too many runs
runs: 10000000
scenarios:
  - name: a

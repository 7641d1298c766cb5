# expect: burn-in-outside.yaml:4:1: burn_in_s: 12 s is not allowed: give 0 ≤ burn_in_s < duration_s = 10 s
# expect: divergence_nees: -1 is not allowed: give a NEES > 0 (or .inf: never end a run on NEES)
description: a burn-in longer than the run, and a negative divergence threshold
burn_in_s: 12
divergence_nees: -1
scenarios:
  - name: a

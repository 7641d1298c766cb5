# expect: no-reading-after-burn-in.yaml:3:1: burn_in_s: 9.95 s leaves no reading after it in a run of 10 s
description: a burn-in that leaves the analysis averages no step (the last reading is at 9.9 s)
burn_in_s: 9.95
scenarios:
  - name: a

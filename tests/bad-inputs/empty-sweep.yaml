# expect: empty-sweep.yaml:4:3: sweep.q_scale: is empty: list the q_scale values to sweep
description: a q_scale sweep without values
sweep:
  q_scale: []
scenarios:
  - name: a

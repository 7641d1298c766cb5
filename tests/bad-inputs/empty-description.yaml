# expect: empty-description.yaml:2:1: description: is empty: say in a sentence what the experiment shows
description: "  "
scenarios:
  - name: a

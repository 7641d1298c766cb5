# expect: path-escape.yaml:4:5: scenarios[0].name: `../../etc/passwd` is not allowed: use lower-case letters, digits, `-` and `_` (it names files)
description: a scenario name that escapes the output folder
scenarios:
  - name: ../../etc/passwd

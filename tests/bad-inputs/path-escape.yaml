# expect: path-escape.yaml:4:5: scenarios[0].name: `../../etc/passwd` is not allowed (it names files): use lower-case letters, digits, `-`, `_`, `.` and `@`, at most 64 characters, not starting with `.` and without `..`
description: a scenario name that escapes the output folder
scenarios:
  - name: ../../etc/passwd

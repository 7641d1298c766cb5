# expect: the file name `a-file-name-longer-than-sixty-four-characters-is-refused-as-an-experiment-name` is not a safe experiment name (it names the output folders): use lower-case letters, digits, `-`, `_`, `.` and `@`, at most 64 characters
# problems: 1
description: An experiment whose file name is longer than 64 characters.
scenarios:
  - name: a

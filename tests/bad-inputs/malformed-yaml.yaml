# expect: malformed-yaml.yaml:4:
# expect: did not find expected
description: a flow mapping that is never closed
scenarios: [ { name: a ]

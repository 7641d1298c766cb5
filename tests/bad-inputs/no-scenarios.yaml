# expect: no-scenarios.yaml:3:1: scenarios: is empty
description: an experiment with nothing to run
scenarios: []

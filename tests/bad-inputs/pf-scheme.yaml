# expect: pf-scheme.yaml:4:17: estimators[0].scheme: "multinomial" is not a scheme: regularised or bootstrap
description: a particle filter scheme that does not exist
estimators:
  - { name: pf, scheme: multinomial }
scenarios:
  - name: a

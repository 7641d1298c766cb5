# expect: duplicate-label.yaml:5:3: estimators[1]: `ukf` appears twice: give one of them a distinct `label`
description: the same estimator twice without labels
estimators:
  - ukf
  - name: ukf
    alpha: 0.5
scenarios:
  - name: a

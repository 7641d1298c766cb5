# expect: singular-ensemble.yaml:4:19: estimators[0].members: 2 members for 2 states give a singular covariance
description: an EnKF with as many members as states, with the default NEES divergence rule
estimators:
  - { name: enkf, members: 2 }
scenarios:
  - name: a

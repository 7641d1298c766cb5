# expect: wrong-parameter.yaml:5:5: estimators[0].alpha: `ekf-analytic` takes no `alpha` (its parameters: inflation)
description: a UKF parameter given to the EKF
estimators:
  - name: ekf-analytic
    alpha: 0.5
scenarios:
  - name: a

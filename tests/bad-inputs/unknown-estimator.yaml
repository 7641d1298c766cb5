# expect: unknown-estimator.yaml:5:5: estimators[1].name: unknown estimator `kalman` (known: ekf-analytic, ekf-fd, ukf, naive-diff, ekf-faer, ukf-faer, ckf, iekf, enkf, pf, ekf-sage-husa, ekf-akhlaghi, rts-ekf, rts-ukf, sr-ukf, sr-ckf, sr-ekf, imm, etkf, letkf)
description: an estimator that does not exist
estimators:
  - ukf
  - name: kalman
scenarios:
  - name: a

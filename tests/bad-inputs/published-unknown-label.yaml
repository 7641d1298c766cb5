# expect: published-unknown-label.yaml:9:5: published.values.etkf: `etkf` is not an estimator label of this experiment (labels: ekf-analytic, ukf)
# expect: published.metric: `rmse_everything` is not a metric of this plant (e.g. rmse_state_a, spread_a, rmse_theta)
description: a published value for an estimator the experiment does not run
estimators: [ekf-analytic, ukf]
published:
  source: a paper
  metric: rmse_everything
  values:
    etkf: 0.6
scenarios:
  - name: a

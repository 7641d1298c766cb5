description: >-
  The nominal loop with no disturbance: the estimators' steady-state error and
  consistency, the reference every other experiment is read against.
runs: 100
scenarios:
  - name: nominal
    description: No events; the defaults of docs/plants/pendulum.md.

# The plant with its parameters identified from data by
#   estlab identify data/fixtures/dfki/energy_shaping_swingup.csv data/fixtures/dfki/ddp_swingup.csv data/fixtures/dfki/pd_system_identification.csv --plant plants/dfki-pendulum-lag.yaml --params inertia,mass_offset,coulomb,offset,actuator.lag --estimator ukf --intervals wald --runs 5 --seed 2026 --name identify-dfki-lag
# (reports/<name>/identification.md has the intervals and the checks).
kind: dfki-pendulum
actuator:
  lag: 0.016372514321480815
  filters_know_actuator: true
inertia: 0.20617079522083948
mass_offset: 0.4270214623894541
coulomb: 0.09828325880407066
offset: 0.04882245773785403

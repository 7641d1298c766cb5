# The plant with its parameters identified from data by
#   estlab identify data/fixtures/dfki/energy_shaping_swingup.csv data/fixtures/dfki/pd_system_identification.csv --params inertia,mass_offset,viscous,coulomb,offset --estimator ukf --intervals wald --validate data/fixtures/dfki/ddp_swingup.csv --runs 5 --seed 2026 --name identify-dfki-loo-ddp
# (reports/<name>/identification.md has the intervals and the checks).
kind: dfki-pendulum
inertia: 0.2365720260349947
mass_offset: 0.4968966524957803
viscous: 0.00004707000192988709
coulomb: 0.19384871203753434
offset: 0.06533276848987904

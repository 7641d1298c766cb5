# The plant with its parameters identified from data by
#   estlab identify data/fixtures/dfki/energy_shaping_swingup.csv data/fixtures/dfki/ddp_swingup.csv data/fixtures/dfki/pd_system_identification.csv --params inertia,mass_offset,viscous,coulomb,offset --estimator ukf --runs 5 --seed 2026 --name identify-dfki
# (reports/<name>/identification.md has the intervals and the checks).
kind: dfki-pendulum
inertia: 0.1966212608933801
mass_offset: 0.40737821878593633
viscous: 0.000047070011725304655
coulomb: 0.21149397636823128
offset: 0.05405216984218641

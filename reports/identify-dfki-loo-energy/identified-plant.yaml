# The plant with its parameters identified from data by
#   estlab identify data/fixtures/dfki/ddp_swingup.csv data/fixtures/dfki/pd_system_identification.csv --params inertia,mass_offset,viscous,coulomb,offset --estimator ukf --intervals wald --validate data/fixtures/dfki/energy_shaping_swingup.csv --runs 5 --seed 2026 --name identify-dfki-loo-energy
# (reports/<name>/identification.md has the intervals and the checks).
kind: dfki-pendulum
inertia: 0.1613530326191208
mass_offset: 0.3487562816786498
viscous: 0.00004707005814917156
coulomb: 0.2562145366746627
offset: -0.05078953718760713

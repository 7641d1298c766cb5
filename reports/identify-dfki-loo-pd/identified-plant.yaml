# The plant with its parameters identified from data by
#   estlab identify data/fixtures/dfki/energy_shaping_swingup.csv data/fixtures/dfki/ddp_swingup.csv --params inertia,mass_offset,viscous,coulomb,offset --estimator ukf --intervals wald --validate data/fixtures/dfki/pd_system_identification.csv --runs 5 --seed 2026 --name identify-dfki-loo-pd
# (reports/<name>/identification.md has the intervals and the checks).
kind: dfki-pendulum
inertia: 0.19511543411199617
mass_offset: 0.39816771294534287
viscous: 0.00004707000134291313
coulomb: 0.23096828101258576
offset: 0.08777784356982228

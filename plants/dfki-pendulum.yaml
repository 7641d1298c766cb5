# DFKI's torque-limited simple pendulum (docs/plants/dfki-pendulum.md) as a model
# file: θ = 0 hangs down, the identified viscous and smoothed Coulomb friction.
# `plant: { file: ../plants/dfki-pendulum.yaml }` reproduces `plant: { kind:
# dfki-pendulum }` on the real-swingup replays (crates/sim/tests/model_file.rs).
kind: model
name: dfki-pendulum-file
description: DFKI's torque-limited pendulum, the model identified from its logs.
states:
  theta: { unit: rad }
  omega: { unit: rad/s }
inputs:
  torque: { min: -1.5, max: 1.5, unit: N·m }
parameters:
  inertia: 6.259e-2
  mass_offset: 1.022e-1
  viscous: 4.707e-2
  coulomb: 1.839e-1
  coulomb_slope: 100
  offset: -7.586e-2
  g: 9.81
  kp: 2
  kd: 0.2
dynamics:
  theta: omega
  omega: (torque - mass_offset*g*sin(theta) - viscous*omega - coulomb*atan(coulomb_slope*omega) - offset)/inertia
# Explicit Euler at 50 Hz is unstable for the stiff friction: RK4, 4 substeps.
discretisation: { truth: rk4, truth_substeps: 10, filter: rk4, filter_substeps: 4 }
sensors:
  theta: { measure: theta, sigma: 0.06, rate_hz: 10 }
process_noise:
  white_acceleration: [ { position: theta, velocity: omega, q: 5 } ]
# A replay starts at its first reading; ω unknown: 0 ± 1 rad/s.
prior: { mean: [0.0, 0.0], std: [0.06, 1.0] }
controller:                         # simulated runs only: a replay applies the logged torque
  law: { torque: -kp*theta_hat - kd*omega_hat }
sketch: { segments: [ [[0, 0], [0.5*sin(theta), -0.5*cos(theta)]] ] }
phase: [theta, omega]

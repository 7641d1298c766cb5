# The inverted pendulum (plants/pendulum.yaml) whose motor answers a torque
# command through a first-order lag: the applied torque `tau` is a state, with
# `(torque - tau)/lag` as its dynamics (docs/actuator.md). The same lag as the
# actuator section's `lag: 0.04`, written into the model: the filters estimate
# the torque the motor is applying. crates/sim/tests/actuator.rs checks this
# file's truth against the same system written by hand (to 1e-12), and the
# built-in pendulum with `actuator: { lag: 0.04 }` against it (they differ by
# Runge-Kutta's error alone).
kind: model
name: pendulum-motor-lag
description: The inverted pendulum on a ±15 N·m motor with a 40 ms torque lag, read by a noisy angle sensor.
states:
  theta: { unit: rad }
  omega: { unit: rad/s }
  tau: { unit: N·m }
inputs:
  torque: { min: -15.0, max: 15.0, unit: N·m }
parameters: { g: 9.81, length: 1.0, mass: 1.0, damping: 0.1, lag: 0.04, kp: 30.0, kd: 8.0 }
dynamics:
  theta: omega
  omega: (g/length)*sin(theta) - damping*omega + tau/(mass*length*length)
  tau: (torque - tau)/lag
discretisation: { truth: rk4, truth_substeps: 10, filter: rk4, filter_substeps: 1 }
sensors:
  theta: { measure: theta, sigma: 0.06, rate_hz: 10 }
process_noise:
  white_acceleration: [ { position: theta, velocity: omega, q: 0.05 } ]
# The motor starts at rest (tau = 0) and is known to.
prior: { mean: [0.1, 0.0, 0.0], std: [0.1, 0.5, 1.0e-3] }
q_scale: 4
controller:
  law: { torque: -kp*theta_hat - kd*omega_hat }
failure: { when: abs(theta) > pi/2, reason: "|θ| > π/2" }
sketch: { segments: [ [[0, 0], [length*sin(theta), length*cos(theta)]] ] }
phase: [theta, omega]

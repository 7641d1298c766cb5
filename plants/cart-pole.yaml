# The built-in cart-pole (docs/plants/cart-pole.md) as a model file.
# `plant: { file: ../plants/cart-pole.yaml }` reproduces `plant: { kind: cart-pole }`
# with its default noise, LQR controller and prior (crates/sim/tests/model_file.rs).
kind: model
name: cart-pole-file
description: A pole balanced on a cart pushed by a ±20 N force, both positions read.
states:
  pos:   { unit: m }
  vel:   { unit: m/s }
  theta: { unit: rad }
  omega: { unit: rad/s }
inputs:
  force: { min: -20.0, max: 20.0, unit: N }
parameters: { g: 9.81, cart_mass: 1.0, pole_mass: 0.1, half_length: 0.5 }
definitions:
  mu: cart_mass + pole_mass
  tt: (force + pole_mass*half_length*omega*omega*sin(theta))/mu
  den: half_length*(4/3 - pole_mass*cos(theta)*cos(theta)/mu)
  theta_dd: (g*sin(theta) - cos(theta)*tt)/den
dynamics:
  pos: vel
  vel: tt - pole_mass*half_length*theta_dd*cos(theta)/mu
  theta: omega
  omega: theta_dd
discretisation: { truth: rk4, truth_substeps: 10, filter: euler, filter_substeps: 1 }
sensors:
  pos:   { measure: pos, sigma: 0.005, rate_hz: 10 }
  theta: { measure: theta, sigma: 0.06, rate_hz: 10 }
process_noise:
  white_acceleration:
    - { position: pos, velocity: vel, q: 0.05 }
    - { position: theta, velocity: omega, q: 0.05 }
prior: { mean: [0.0, 0.0, 0.05, 0.0], std: [0.01, 0.1, 0.05, 0.2] }
q_scale: 4
controller:
  lqr: { q: [10, 1, 100, 1], r: 1 }
failure: { when: abs(theta) > pi/2, reason: "pole fell" }
sketch:
  segments:
    - [[pos - 0.15, 0], [pos + 0.15, 0], [pos + 0.15, 0.15], [pos - 0.15, 0.15], [pos - 0.15, 0]]
    - [[pos, 0.15], [pos + 2*half_length*sin(theta), 0.15 + 2*half_length*cos(theta)]]
focus: omega
phase: [theta, omega]

# expect: dynamics.omega: domega/dt is inf at the prior mean (theta = 0.1, omega = 0, torque = 0, g = 9.81, length = 1, mass = 1, damping = 0.1; inputs 0, t = 0)
# expect: ∂(domega/dt)/∂omega is -inf at the prior mean (omega = 0, damping = 0.1; inputs 0, t = 0)
# expect: change the prior or the expression
kind: model
name: pendulum-file
description: An inverted pendulum on a ±15 N·m torque motor, read by a noisy angle sensor.
states:
  theta: { unit: rad }
  omega: { unit: rad/s }
inputs:
  torque: { min: -15.0, max: 15.0, unit: N·m }
parameters: { g: 9.81, length: 1.0, mass: 1.0, damping: 0.1, kp: 30.0, kd: 8.0 }
dynamics:
  theta: omega
  omega: (g/length)*sin(theta) - damping*log(omega) + torque/(mass*length*length)
discretisation: { truth: rk4, truth_substeps: 10, filter: euler, filter_substeps: 1 }
sensors:
  theta: { measure: theta, sigma: 0.06, rate_hz: 10 }
process_noise:
  white_acceleration: [ { position: theta, velocity: omega, q: 0.05 } ]
prior: { mean: [0.1, 0.0], std: [0.1, 0.5] }
q_scale: 4
controller:
  law: { torque: -kp*theta_hat - kd*omega_hat }
failure: { when: abs(theta) > pi/2, reason: "|θ| > π/2" }
sketch: { segments: [ [[0, 0], [length*sin(theta), length*cos(theta)]] ] }
phase: [theta, omega]

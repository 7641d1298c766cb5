# expect: infinite-sigma.yaml:4:3: noise.sigma_z: inf rad is not allowed: a positive finite number is required
description: infinite noise
noise:
  sigma_z: .inf
scenarios:
  - name: a

# expect: cart-pole-lqr-no-weights.yaml:5:1: controller: the LQR Riccati iteration reached no gain that keeps the cart-pole linearised upright from growing with these weights (with every lqr_q 0, nothing holds the cart from drifting): give at least one state a weight > 0
# problems: 1
description: A cart-pole LQR with no state weighted (before, it ran uncontrolled, K = 0, without a word).
plant: { kind: cart-pole }
controller: { lqr_q: [0, 0, 0, 0] }
scenarios:
  - name: a

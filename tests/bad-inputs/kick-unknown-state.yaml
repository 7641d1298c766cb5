# expect: kick-unknown-state.yaml:7:25: scenarios[0].events[0].kick.delta_alpha: unknown field `delta_alpha`: a kick has `t` and `delta_<state>` for states pos, vel, theta, omega
description: a kick on a state the cart-pole does not have
plant: { kind: cart-pole }
scenarios:
  - name: a
    events:
      - kick: { t: 6.0, delta_alpha: 1.0 }

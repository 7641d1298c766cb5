# expect: chain-size.yaml:3:23: plant.pendulums: 12 is not on offer: the chain has 10 or 32 pendulums (20 or 64 states); its size is a compile-time constant, so another one needs a line in `SIZES` and in `plant_table!` (crates/sim/src/plants/)
description: A chain of a size that is not built in.
plant: { kind: chain, pendulums: 12 }
scenarios:
  - name: nominal
    description: No events.

# expect: chain-size.yaml:3:23: plant.pendulums: 12 is not on offer: the chain has 10 or 32 pendulums (20 or 64 states); its size is a compile-time constant, so another one needs a line in `SIZES`, a row in its `plant_table_rows!` block, a `chain_plant!` line and an arm in `ChainPlant::from_sections` (crates/sim/src/plants/chain.rs)
description: A chain of a size that is not built in.
plant: { kind: chain, pendulums: 12 }
scenarios:
  - name: nominal
    description: No events.

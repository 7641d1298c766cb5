# expect: unknown-filter-model.yaml:3:10: plant.filter_model: unknown discretisation `rk45` (allowed: euler, rk4)
description: a filters' discretisation that does not exist
plant: { filter_model: rk45 }
scenarios:
  - name: a

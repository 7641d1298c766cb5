# expect: zero-substeps.yaml:3:10: plant.substeps: 0 is not allowed: at least 1 RK4 substep is required
description: a truth integrated with no RK4 substeps
plant: { substeps: 0 }
scenarios:
  - name: a

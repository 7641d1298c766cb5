# expect: mixed-replay.yaml:5:1: scenarios: mixes replayed logs and simulated scenarios: put them in two experiments
description: a replayed log next to a simulated scenario
rates: { filter_hz: 50, sensor_hz: 10 }
plant: { kind: dfki-pendulum }
scenarios:
  - name: ddp
    log: { file: ../../data/fixtures/dfki/ddp_swingup.csv }
  - name: simulated

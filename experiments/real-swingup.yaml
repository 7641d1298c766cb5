# Real hardware: three measured runs of DFKI's torque-limited pendulum, replayed
# open loop through every estimator (docs/replay.md).
description: >-
  Three logs of a real pendulum (DFKI's torque-limited rig, data/fixtures/dfki/):
  the logged torque drives the filters open loop, the encoder angle decimated to
  10 Hz plus N(0, 0.06²) is what they see, and the motor driver's velocity, which
  no estimator sees, is the reference. Which estimator reconstructs the velocity
  best on real data, and is any of them consistent there?
runs: 20
rates: { filter_hz: 50, sensor_hz: 10 }
plant: { kind: dfki-pendulum }
filter: { q_scale: 1 }
estimators: [ekf-analytic, ekf-fd, ukf, naive-diff]
scenarios:
  - name: energy-shaping
    description: Energy-shaping swing-up, 20 s logged at 200 Hz.
    log: { file: ../data/fixtures/dfki/energy_shaping_swingup.csv }
  - name: ddp
    description: DDP swing-up, 6 s logged at 500 Hz.
    log: { file: ../data/fixtures/dfki/ddp_swingup.csv }
  - name: pd-identification
    description: The PD tracking run the model was identified from, 3.9 s at 300 Hz.
    log: { file: ../data/fixtures/dfki/pd_system_identification.csv }

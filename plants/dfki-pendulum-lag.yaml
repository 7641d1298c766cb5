# The DFKI rig (kind dfki-pendulum, its published parameters) with a torque lag
# for `estlab identify` to start from: a first-order lag of 10 ms between the
# logged torque and the torque on the link, known to the filters
# (docs/actuator.md). `just identify-dfki` fits it with the rig's parameters
# (reports/identify-dfki-lag/) to ask whether motor dynamics are what the
# five-parameter fit leaves in the innovations.
kind: dfki-pendulum
actuator: { lag: 0.01 }

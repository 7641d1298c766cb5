# Lorenz (1996): 40 states on a ring, forcing F = 8, with the settings of Sakov & Oke
# (2008) as DAPPER reproduces them (dapper/mods/Lorenz96/sakov2008.py): every state
# read with R = I each step of 0.05, no process noise. experiments/lorenz96.yaml runs it.
kind: model
name: lorenz96
description: Lorenz-96, 40 states on a ring, F = 8, every state read with variance 1.
states:
  x: { count: 40 }
parameters: { F: 8.0 }
dynamics:
  x[i]: (x[i+1] - x[i-2])*x[i-1] - x[i] + F
# One RK4 step per filter step for the truth and for the filters (DAPPER's `with_rk4`).
discretisation: { truth: rk4, truth_substeps: 1, filter: rk4, filter_substeps: 1 }
sensors:
  x0_read: { measure: "x[0]", sigma: 1 }
  x1_read: { measure: "x[1]", sigma: 1 }
  x2_read: { measure: "x[2]", sigma: 1 }
  x3_read: { measure: "x[3]", sigma: 1 }
  x4_read: { measure: "x[4]", sigma: 1 }
  x5_read: { measure: "x[5]", sigma: 1 }
  x6_read: { measure: "x[6]", sigma: 1 }
  x7_read: { measure: "x[7]", sigma: 1 }
  x8_read: { measure: "x[8]", sigma: 1 }
  x9_read: { measure: "x[9]", sigma: 1 }
  x10_read: { measure: "x[10]", sigma: 1 }
  x11_read: { measure: "x[11]", sigma: 1 }
  x12_read: { measure: "x[12]", sigma: 1 }
  x13_read: { measure: "x[13]", sigma: 1 }
  x14_read: { measure: "x[14]", sigma: 1 }
  x15_read: { measure: "x[15]", sigma: 1 }
  x16_read: { measure: "x[16]", sigma: 1 }
  x17_read: { measure: "x[17]", sigma: 1 }
  x18_read: { measure: "x[18]", sigma: 1 }
  x19_read: { measure: "x[19]", sigma: 1 }
  x20_read: { measure: "x[20]", sigma: 1 }
  x21_read: { measure: "x[21]", sigma: 1 }
  x22_read: { measure: "x[22]", sigma: 1 }
  x23_read: { measure: "x[23]", sigma: 1 }
  x24_read: { measure: "x[24]", sigma: 1 }
  x25_read: { measure: "x[25]", sigma: 1 }
  x26_read: { measure: "x[26]", sigma: 1 }
  x27_read: { measure: "x[27]", sigma: 1 }
  x28_read: { measure: "x[28]", sigma: 1 }
  x29_read: { measure: "x[29]", sigma: 1 }
  x30_read: { measure: "x[30]", sigma: 1 }
  x31_read: { measure: "x[31]", sigma: 1 }
  x32_read: { measure: "x[32]", sigma: 1 }
  x33_read: { measure: "x[33]", sigma: 1 }
  x34_read: { measure: "x[34]", sigma: 1 }
  x35_read: { measure: "x[35]", sigma: 1 }
  x36_read: { measure: "x[36]", sigma: 1 }
  x37_read: { measure: "x[37]", sigma: 1 }
  x38_read: { measure: "x[38]", sigma: 1 }
  x39_read: { measure: "x[39]", sigma: 1 }
process_noise: none
# N(e0, 0.001·I): the first state 1, the others 0.
prior:
  mean: [1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]
  std: [0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379, 0.03162277660168379]
focus: x_0
phase: [x_0, x_1]
shown: [x_0, x_1, x_2, x_39]

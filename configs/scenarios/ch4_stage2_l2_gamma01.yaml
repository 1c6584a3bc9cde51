# Chapter 4, stage 2 with the thesis' gamma = 0.1, run at 200 Hz (stable) - PCH + L2 disturbance attenuation (Theorem 4.2, eq 4.15 with h = nu_e^T Q_hat,
# eq 4.69) under the Gauss-Markov bias of ch4_stage1_disturbed.yaml. gamma = 0.2: at the 50 Hz
# autopilot rate gamma = 0.1 (the thesis' value) diverges, see ch4_stage2_l2_gamma01.yaml and
# benchmarks/study_l2_boundary.py.
name: ch4_stage2_l2_gamma01
description: PCH stage 1 + L2 term (Theorem 4.2), gamma = 0.1 (thesis) at 200 Hz, Gauss-Markov bias
vehicle: ../vehicles/mares.yaml
seed: 3
duration: 300.0
t_settle: 30.0
plant: {dt: 0.005, actuator: ideal}
current:
  gauss_markov:
    T: [20, 20, 20, 20, 20, 20]        # s
    B: [1.5, 1.5, 0.7, 0, 0, 0.3]      # stationary sigma = B sqrt(T/2): 4.7 N, 4.7 N, 2.2 N, 0.95 N m
    b_max: [10, 10, 5, 0, 0, 2]
initial: {position: [10.0, 0.0, 10.0], euler_deg: [0, 0, 90]}
reference:
  type: circle
  center: [0.0, 0.0]
  radius: 10.0
  depth: 10.0
  v_max: 1.0
  t_ramp: 40.0
controller:
  type: pch
  rate: 200.0           # Hz; at 50 Hz this gamma diverges (roll: h d / M_pp > 2)
  form: tracking
  Q_hat: [40, 40, 40, 20, 60, 60]
  D_a: [40, 60, 60, 0.5, 20, 20]
  gamma: 0.1

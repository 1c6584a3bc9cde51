# Chapter 4, baseline for stage 2: stage 1 (tracking form) alone under the Gauss-Markov bias of
# ch4_stage2_l2.yaml (same seed, same bias history), so the L2 term's effect can be read off.
name: ch4_stage1_disturbed
description: PCH stage 1 (tracking form) under a Gauss-Markov bias, no L2 term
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
  rate: 50.0
  form: tracking
  Q_hat: [40, 40, 40, 20, 60, 60]
  D_a: [40, 60, 60, 0.5, 20, 20]

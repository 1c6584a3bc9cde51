# Chapter 4, stage 3 in the tracking form with Phi^T = -diag(|nu| nu): adaptive L2 (Theorem 4.3) with a 5 % drag error on the true vehicle,
# no exogenous disturbance (fig 4.7); XY circle, ideal 6-DOF actuator.
name: ch4_stage3_adaptive_tracking
description: adaptive PCH (tracking form, corrected Phi), true drag x1.05, no disturbance
vehicle: ../vehicles/mares.yaml
true_vehicle: {drag_scale: 1.05}
seed: 4
duration: 300.0
t_settle: 30.0
plant: {dt: 0.005, actuator: ideal}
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
  adaptive:
    Q: [20, 20, 20, 0.1, 5, 5]      # estimator gain (eq 4.27 with K2 of Theorem 4.3)
    phi_form: corrected               # thesis: Phi^T = -diag|nu| (eq 4.73) | corrected: -diag(|nu| nu)

# Chapter 4, stage 1 in the tracking form (nu_t = nu - J^-1 eta_d_dot; see autopilot/control/pch.py).
name: ch4_stage1_tracking
description: PCH stage 1, tracking form (error coordinates), XY circle, nominal model
vehicle: ../vehicles/mares.yaml
seed: 1
duration: 300.0
t_settle: 30.0
plant: {dt: 0.005, actuator: ideal}
initial: {position: [10.0, 0.0, 10.0], euler_deg: [0, 0, 90]}
reference:
  type: circle
  center: [0.0, 0.0]
  radius: 10.0          # m
  depth: 10.0           # m
  v_max: 1.0            # m/s
  t_ramp: 40.0          # s (speed ramps 0 -> v_max -> 0)
controller:
  type: pch
  rate: 50.0            # Hz
  form: tracking        # literal (eq 4.44) | tracking (error coordinates)
  Q_hat: [40, 40, 40, 20, 60, 60]       # position N/m, angle N m/rad
  D_a: [40, 60, 60, 0.5, 20, 20]       # N s/m, N m s/rad (roll kept small: tiny inertia)

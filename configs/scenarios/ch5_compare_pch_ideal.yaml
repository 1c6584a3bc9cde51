# Section 5.4.3 under conditions where the backstepping baseline can run at all: ideal
# 6-DOF actuator (no saturation, no lag; only surge, pitch, yaw used), no current, start
# on the path, controller at 200 Hz. Companion of ch5_compare_pch.yaml.
name: ch5_compare_pch_ideal
description: IDEAL CONDITIONS - underactuated PCH + LOS, spiral, 3-DOF actuation (surge, pitch, yaw)
vehicle: ../vehicles/mares.yaml
seed: 6
duration: 800.0
t_settle: 100.0
t_metrics_end: 740.0             # s, before the final speed ramp (LOS to a stopping point)
plant: {dt: 0.001, actuator: ideal}   # 5 plant steps per 200 Hz control tick (0.002 s did not divide it)
initial: {position: [20.0, 0.0, 2.0], euler_deg: [0, 0, 90]}   # on the path
reference:
  type: helix
  center: [0.0, 0.0]
  radius: 20.0
  z0: 2.0
  slope: 0.08
  z_max: 60.0
  v_max: 1.0
  t_ramp: 60.0
controller:
  type: underactuated_pch
  form: thesis                     # eq 5.15 as printed (the thesis' runs); the default is bounded
  rate: 200.0                # Hz: backstepping diverges at 50 Hz even here
  actuated: [surge, pitch, yaw]      # heave not actuated here (the thrusters give it 0)
  q_pos: 5.0
  q_ang: 50.0
  D_a: [5, 0, 0, 0, 30, 30]
  los_look_ahead: 3.0

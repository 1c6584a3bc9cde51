# Section 5.4.3: the PCH side of the comparison on the full-space spiral with
# 3-DOF actuation (surge force, pitch and yaw moments; heave commanded 0), same vehicle and
# current as ch5_compare_pch. Thruster saturation on: compare peak_command and errors.
name: ch5_compare_pch
description: underactuated PCH + LOS, spiral, 3-DOF actuation (surge, pitch, yaw)
vehicle: ../vehicles/mares.yaml
seed: 6
duration: 800.0
t_settle: 100.0
t_metrics_end: 740.0             # s, before the final speed ramp (LOS to a stopping point)
plant: {dt: 0.005, actuator: thrusters}
current:
  gauss_markov:
    T: [60, 60, 60, 60, 60, 60]
    B: [0.5, 0.5, 0.25, 0, 0, 0]
    b_max: [6, 6, 3, 0, 0, 0]
initial: {position: [15.0, -8.0, 0.5], euler_deg: [0, 0, 0]}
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
  rate: 50.0
  actuated: [surge, pitch, yaw]      # heave not actuated here (the thrusters give it 0)
  q_pos: 5.0
  q_ang: 50.0
  D_a: [5, 0, 0, 0, 30, 30]
  los_look_ahead: 3.0

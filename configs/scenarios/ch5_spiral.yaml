# Chapter 5: underactuated PCH + LOS, full-space spiral from near the surface down to 60 m
# (figs 5.9-5.12); same gains as ch5_circle, stronger current bias; 800 s.
name: ch5_spiral
description: underactuated PCH + LOS, descending helix r=20 m from 2 m to 60 m depth
vehicle: ../vehicles/mares.yaml
seed: 6
duration: 800.0
t_settle: 100.0
t_metrics_end: 740.0             # s, before the final speed ramp (LOS to a stopping point)
plant: {dt: 0.005, actuator: thrusters}
current:
  gauss_markov:
    T: [60, 60, 60, 60, 60, 60]
    B: [0.5, 0.5, 0.25, 0, 0, 0]      # stationary sigma 2.7 N, 2.7 N, 1.4 N
    b_max: [6, 6, 3, 0, 0, 0]
initial: {position: [15.0, -8.0, 0.5], euler_deg: [0, 0, 0]}
reference:
  type: helix
  center: [0.0, 0.0]
  radius: 20.0
  z0: 2.0                           # m, start depth
  slope: 0.08                       # m of depth per m along the horizontal path
  z_max: 60.0                       # m, bottom: the reference levels off there
  v_max: 1.0
  t_ramp: 60.0
controller:
  type: underactuated_pch
  form: thesis                     # eq 5.15 as printed (the thesis' runs); the default is bounded
  rate: 50.0
  actuated: [surge, heave, pitch, yaw]
  q_pos: 5.0
  q_ang: 50.0
  D_a: [5, 0, 40, 0, 30, 30]
  los_look_ahead: 3.0

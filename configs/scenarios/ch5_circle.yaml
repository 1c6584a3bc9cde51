# Chapter 5: underactuated PCH (4 thrusters: surge, heave, pitch, yaw) with line-of-sight
# desired attitude, horizontal circle at 25 m depth, initial position error (figs 5.5-5.8),
# Gauss-Markov current bias, thrusters with saturation (+51/-40 N) and 0.1 s lag.
name: ch5_circle
description: underactuated PCH + LOS, circle r=20 m at 25 m, initial error, current bias
vehicle: ../vehicles/mares.yaml
seed: 5
duration: 400.0
t_settle: 100.0
plant: {dt: 0.005, actuator: thrusters}
current:
  gauss_markov:
    T: [60, 60, 60, 60, 60, 60]
    B: [0.3, 0.3, 0.15, 0, 0, 0]      # stationary sigma 1.6 N, 1.6 N, 0.8 N
    b_max: [4, 4, 2, 0, 0, 0]
initial: {position: [15.0, -8.0, 22.0], euler_deg: [0, 0, 0]}
reference:
  type: circle
  center: [0.0, 0.0]
  radius: 20.0
  depth: 25.0
  v_max: 1.0
  t_ramp: 60.0
controller:
  type: underactuated_pch
  form: thesis                     # eq 5.15 as printed (the thesis' runs); the default is bounded
  rate: 50.0
  actuated: [surge, heave, pitch, yaw]
  q_pos: 5.0                        # N/m           (eq 5.13)
  q_ang: 50.0                       # N m/rad, 10 q_pos as the thesis advises
  D_a: [5, 0, 40, 0, 30, 30]        # extra damping on u, w, q, r only (eq 5.19)
  los_look_ahead: 3.0               # m, LOS guard (aim ahead of the reference point)

# Beyond chapter 6: fused observer, beacon at 0.2 Hz with 30 % dropout, 0.5 s processing delay and
# range-dependent noise (issue 4, item 3). Controller: the underactuated PCH of ch5_circle. feedback: truth (case 1:
# the observer runs beside a state-feedback loop) or estimate (case 2: output feedback).
name: ch6_fused_02hz
description: fused observer (INS + depth + beacon at 0.2 Hz, 30 % dropout, 0.5 s delay), output feedback
vehicle: ../vehicles/mares.yaml
sensors: ../sensors/slow_beacon.yaml
seed: 8
duration: 800.0
t_settle: 100.0
t_metrics_end: 740.0
plant: {dt: 0.005, actuator: thrusters}
current:
  gauss_markov:
    T: [60, 60, 60, 60, 60, 60]
    B: [0.3, 0.3, 0.15, 0, 0, 0]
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
  q_pos: 5.0
  q_ang: 50.0
  D_a: [5, 0, 40, 0, 30, 30]
  los_look_ahead: 3.0
sensor_overrides:                  # merged into the sensor file
  beacon: {rate: 0.2}               # Hz
observer:
  type: fused                       # pch (INS + depth) | fused (+ beacon fixes)
  feedback: estimate                # estimate (output feedback) | truth (state feedback)
  initial_error: {position: [0.0, 0.0, 1.0], euler_deg: [2, 2, 5], nu: [0.1, 0, 0, 0, 0, 0]}

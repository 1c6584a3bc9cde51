# The vehicle as missions fly it (auv run of a .plan / .waypoints file, and the shipped missions):
# MARES trimmed slightly positive, as field AUVs are (a vehicle that loses power floats up), the
# field sensor suite (INS, depth, acoustic beacon at 1 Hz with 30 % dropout, and a GNSS receiver
# that fixes only at the surface), the bounded form of the underactuated PCH law on the fused
# observer, the ch6 Gauss-Markov current. It launches afloat at its home (the NED origin).
# The reference is only used when this file is flown as a scenario (`auv sim`, `auv run
# field.yaml`): the ch6 circle, 20 m round at 10 m depth.
name: field
description: MARES trimmed 1 % positive, INS + depth + beacon + surface GNSS, bounded law, fused observer
vehicle: ../vehicles/mares.yaml
vehicle_overrides:
  restoring: {buoyancy_ratio: 1.01}   # B / W: 3.1 N positive (a dead vehicle floats up)
sensors: ../sensors/field.yaml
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
initial: {position: [0.0, 0.0, 0.0], euler_deg: [0, 0, 0]}    # afloat at home
reference:
  type: circle
  center: [0.0, 0.0]
  radius: 20.0
  depth: 10.0
  v_max: 1.0
  t_ramp: 60.0
controller:
  type: underactuated_pch
  form: bounded                     # the saturation-aware form of eq 5.15 (the default)
  rate: 50.0
  actuated: [surge, heave, pitch, yaw]
  q_pos: 5.0
  q_ang: 50.0
  D_a: [5, 0, 40, 0, 30, 30]
  los_look_ahead: 3.0
observer:
  type: fused
  feedback: estimate
  initial_error: {position: [0.5, -0.5, 0.2], euler_deg: [2, 2, 5]}

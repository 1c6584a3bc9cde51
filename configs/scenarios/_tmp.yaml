controller:
  D_a:
  - 5
  - 0
  - 40
  - 0
  - 30
  - 30
  actuated:
  - surge
  - heave
  - pitch
  - yaw
  los_look_ahead: 3.0
  q_ang: 50.0
  q_pos: 5.0
  rate: 50.0
  type: underactuated_pch
current:
  gauss_markov:
    B:
    - 0.3
    - 0.3
    - 0.15
    - 0
    - 0
    - 0
    T:
    - 60
    - 60
    - 60
    - 60
    - 60
    - 60
    b_max:
    - 4
    - 4
    - 2
    - 0
    - 0
    - 0
description: PCH observer (INS + depth) in the loop (output feedback), circle at 25
  m, 800 s
duration: 300
initial:
  euler_deg:
  - 0
  - 0
  - 0
  position:
  - 15.0
  - -8.0
  - 22.0
name: ch6_pch_observer
observer:
  feedback: estimate
  initial_error:
    euler_deg:
    - 2
    - 2
    - 5
    nu:
    - 0.1
    - 0
    - 0
    - 0
    - 0
    - 0
    position:
    - 0.0
    - 0.0
    - 1.0
  type: pch
plant:
  actuator: thrusters
  dt: 0.005
reference:
  center:
  - 0.0
  - 0.0
  depth: 25.0
  radius: 20.0
  t_ramp: 60.0
  type: circle
  v_max: 1.0
seed: 8
sensors: ../sensors/default.yaml
t_metrics_end: null
t_settle: 100.0
vehicle: ../vehicles/mares.yaml

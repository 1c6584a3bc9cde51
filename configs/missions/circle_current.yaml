# The thesis' chapter 5 circle (r = 20 m at 25 m, figs 5.5-5.8) flown while the sea changes:
# a constant 0.2 m/s current sets in at 150 s, the Gauss-Markov bias strengthens at 250 s, and
# the port tail thruster fails from 300 s to 330 s.
name: circle_current
description: ch5 circle at 25 m; current onset, stronger bias, 30 s tail thruster failure
scenario: ../scenarios/ch5_circle.yaml
controller: {form: bounded}       # the saturation-aware law (the scenario pins the thesis form)
origin: {lat: 41.185, lon: -8.705, alt: 0.0}
duration: 400.0
trajectory:                       # the keys of a scenario's reference: section
  type: circle
  center: [0.0, 0.0]              # m NED
  radius: 20.0                    # m
  depth: 25.0                     # m
  v_max: 1.0                      # m/s
  t_ramp: 60.0                    # s
events:
  - {t: 150.0, type: current_change, velocity_ned: [0.2, 0.0, 0.0]}
  - {t: 250.0, type: current_change, B: [0.5, 0.5, 0.25, 0, 0, 0], b_max: [6, 6, 3, 0, 0, 0]}
  - {t: 300.0, type: thruster_failure, thruster: tail_port, until: 330.0}

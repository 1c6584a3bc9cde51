# The thesis' chapter 5 spiral (helix r = 20 m from 2 m down to 60 m, figs 5.9-5.12) with a
# fault script: beacon dropout bursts, a GCS link loss, and the aft vertical thruster lost for
# good at 600 s.
name: spiral_faults
description: ch5 spiral 2 m -> 60 m; beacon dropout bursts, GCS link loss, permanent thruster loss
scenario: ../scenarios/ch5_spiral.yaml
controller: {form: bounded}       # the saturation-aware law (the scenario pins the thesis form)
origin: {lat: 41.185, lon: -8.705, alt: 0.0}
duration: 800.0
trajectory:
  type: helix
  center: [0.0, 0.0]
  radius: 20.0
  z0: 2.0                         # m, start depth
  slope: 0.08                     # m of depth per m of horizontal path
  z_max: 60.0                     # m, bottom
  v_max: 1.0
  t_ramp: 60.0
events:
  - {t: 200.0, type: sensor_dropout, sensor: beacon, until: 260.0, probability: 0.8}
  - {t: 400.0, type: sensor_dropout, sensor: beacon, until: 430.0, probability: 1.0}
  - {t: 450.0, type: gcs_link_loss, until: 540.0}
  - {t: 600.0, type: thruster_failure, thruster: 3}   # vertical_aft, to the end

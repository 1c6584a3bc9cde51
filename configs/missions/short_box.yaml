# A short box (40 m x 20 m at 6-8 m) with a loiter and return to launch, under the field
# scenario, with a 60 s beacon outage and a depth-sensor dropout burst: the
# end-to-end test of `auv run` (about 30 s of wall time in lockstep).
name: short_box
description: 40 m x 20 m box at 6-8 m, loiter, RTL; beacon outage, depth dropout burst
scenario: ../scenarios/field.yaml       # trimmed MARES, bounded law, fused observer, surface GNSS
origin: {lat: 41.185, lon: -8.705, alt: 0.0}
duration: 600.0
waypoints:
  - {x: 10.0, y: -5.0, depth: 6.0, speed: 1.0}
  - {x: 50.0, y: -5.0, depth: 6.0}
  - {x: 50.0, y: 15.0, depth: 8.0, loiter_s: 15.0}
  - {x: 10.0, y: 15.0, depth: 8.0}
return_to_launch: true
events:
  - {t: 60.0, type: beacon_outage, until: 120.0}
  - {t: 130.0, type: sensor_dropout, sensor: depth, until: 160.0, probability: 0.5}

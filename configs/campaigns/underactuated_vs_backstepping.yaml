# Issue 9, campaign (a): the underactuated PCH controller (thesis form) against backstepping on
# the chapter-5 spiral, over the current-bias strength x the true vehicle's added-mass scale,
# 3 seeds each (the seed drives the Gauss-Markov current). 4 groups x 7 x 3 x 3 seeds = 252 runs.
#
# Duration 400 s instead of the scenarios' 800 s, so that the whole campaign takes ~10 min on
# 2 cores (~4-8 s per run on one worker): the reference ramps up over 0-60 s and down over
# 340-400 s (t_ramp 60 s at both ends), so the metrics window is 100-340 s (t_settle as in the
# base files, t_metrics_end = duration - t_ramp). That is 240 m of the helix at 1 m/s, about
# two laps of the r = 20 m circle, descending from ~5 m to ~25 m. The capsizes the issue
# reports at 1.5 x current happen within the first 400 s (seen at ~330 s), and a capsize
# anywhere in the run (|roll| > pi/2 at any time) is a failure, not only in the window.
name: underactuated_vs_backstepping
description: >-
  Underactuated PCH (thesis form, 3-DOF and 4-DOF; bounded form, 4-DOF) vs backstepping on the chapter-5
  spiral, current-bias strength x added-mass scale of the true vehicle, 3 seeds, 400 s runs.
overrides:
  duration: 400.0
  t_settle: 100.0
  t_metrics_end: 340.0
seeds: [1, 2, 3]
groups:
  - name: pch_thesis_3dof          # surge, pitch, yaw (the section 5.4.3 comparison pair)
    scenario: ../scenarios/ch5_compare_pch.yaml
  - name: pch_thesis_4dof          # surge, heave, pitch, yaw (ch5_spiral, figs 5.9-5.12)
    scenario: ../scenarios/ch5_spiral.yaml
  - name: backstepping             # section 3.4, same 3-DOF actuation as pch_thesis_3dof
    # With saturating thrusters it flips in its base scenario too (README: max roll 3.14); in
    # trial runs of this campaign it capsized within 10 s at every setting tried (0.5 x current).
    scenario: ../scenarios/ch5_compare_backstepping.yaml
  - name: pch_bounded_4dof         # the saturation-aware form (autopilot/control/underactuated_bounded.py)
    scenario: ../scenarios/ch5_spiral.yaml
    overrides: {controller: {form: bounded}}
axes:
  - name: current_scale            # x the base file's B (bias noise) and b_max (bias bound)
    scale: [current.gauss_markov.B, current.gauss_markov.b_max]
    values: [0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0]
  - name: added_mass_scale         # the true vehicle's added mass vs the autopilot's model
    set: true_vehicle.added_mass_scale
    values: [0.8, 1.0, 1.25]
plots:
  envelope: current_scale
  failure_map: [current_scale, added_mass_scale]
  metric: rms_pos_error_m
failure:
  capsize_roll_rad: 1.5707963      # |roll| > pi/2 at any time

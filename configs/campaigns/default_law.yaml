# Which form of the underactuated PCH law is the product default: the thesis form (eq 5.15 as
# printed) against the bounded form, on variants of the shipped scenarios the gains were not
# tuned on: seeds 11-13 (the current and every sensor draw differently), the current bias x
# {1, 1.5, 2}, and the true vehicle's added mass x {0.8, 1, 1.25} against the autopilot's model.
# Two bases: the ch6 circle in output feedback on the fused observer (what missions fly), and
# the ch5 spiral in state feedback (the law alone). 4 groups x 3 x 3 x 3 seeds = 108 runs of
# 400 s (metrics over 100-340 s; a capsize anywhere is a failure).
name: default_law
description: >-
  Thesis vs bounded form of the underactuated PCH law on unseen variants (seeds x current x
  added mass) of ch6_fused_1hz (output feedback) and ch5_spiral (state feedback), 400 s runs.
overrides:
  duration: 400.0
  t_settle: 100.0
  t_metrics_end: 340.0
seeds: [11, 12, 13]
groups:
  - name: circle_fused_thesis
    scenario: ../scenarios/ch6_fused_1hz.yaml
    overrides: {controller: {form: thesis}}
  - name: circle_fused_bounded
    scenario: ../scenarios/ch6_fused_1hz.yaml
    overrides: {controller: {form: bounded}}
  - name: spiral_thesis
    scenario: ../scenarios/ch5_spiral.yaml
    overrides: {controller: {form: thesis}}
  - name: spiral_bounded
    scenario: ../scenarios/ch5_spiral.yaml
    overrides: {controller: {form: bounded}}
axes:
  - name: current_scale            # x the base file's B (bias noise) and b_max (bias bound)
    scale: [current.gauss_markov.B, current.gauss_markov.b_max]
    values: [1.0, 1.5, 2.0]
  - name: added_mass_scale         # the true vehicle's added mass vs the autopilot's model
    set: true_vehicle.added_mass_scale
    values: [0.8, 1.0, 1.25]
plots:
  envelope: current_scale
  failure_map: [current_scale, added_mass_scale]
  metric: rms_pos_error_m
failure:
  capsize_roll_rad: 1.5707963      # |roll| > pi/2 at any time

# Issue 9, campaign (b): the four observers in output feedback (observer.feedback: estimate) on
# the ch6_fused_1hz circle, over the beacon rate x the beacon fix dropout probability, 3 seeds
# (the seed drives the current and every sensor's noise, dropout and outliers).
# 4 groups x 3 x 3 x 3 seeds = 108 runs.
#
# Duration 400 s instead of 800 s, so that the campaign takes ~10 min on 2 cores (~4-8 s per
# run): the metrics window is 100-340 s (t_settle as in the base file; the reference ramps down
# over the last t_ramp = 60 s), about two laps of the r = 20 m circle and 48 beacon periods
# even at 0.2 Hz, long enough for the observers' drift between fixes to show.
#
# The pch observer uses no beacon (INS + depth only): it is the dead-reckoning baseline, flat
# along both axes by construction. The Lyapunov observer's gains stay at their 1 Hz design
# (observer.gains.fix_rate_hz default), so its rows at 0.2 / 0.5 Hz measure robustness to a
# slower beacon than designed for. All four use the same sensor suite (slow_beacon.yaml:
# 0.5 s processing delay, range-dependent noise, 2 % outliers). The controller is the bounded
# form of the underactuated PCH law, so that the comparison is not blurred by the thesis
# law's saturation failures (a 0.2 Hz / 0.3 dropout Lyapunov run rolled to 0.58 rad with it).
name: observers_beacon
description: >-
  Four observers (pch, fused, lyapunov, ekf) in output feedback on the ch6 circle, beacon
  rate x dropout, 3 seeds, 400 s runs.
overrides:
  duration: 400.0
  t_settle: 100.0
  t_metrics_end: 340.0
  observer: {feedback: estimate}
  controller: {form: bounded}      # the saturation-aware law (issue 9 part 1): a run that fails
                                   # here is the observer's failure, not the thesis law's capsize
seeds: [1, 2, 3]
groups:
  - name: pch
    scenario: ../scenarios/ch6_fused_1hz.yaml
    overrides: {observer: {type: pch}}
  - name: fused
    scenario: ../scenarios/ch6_fused_1hz.yaml
    overrides: {observer: {type: fused}}
  - name: lyapunov
    scenario: ../scenarios/ch6_fused_1hz.yaml
    overrides: {observer: {type: lyapunov}}
  - name: ekf
    scenario: ../scenarios/ch6_fused_1hz.yaml
    overrides: {observer: {type: ekf}}
axes:
  - name: beacon_rate_hz
    set: sensor_overrides.beacon.rate
    values: [0.2, 0.5, 1.0]
  - name: beacon_dropout
    set: sensor_overrides.beacon.dropout
    values: [0.0, 0.3, 0.6]
plots:
  envelope: beacon_rate_hz
  failure_map: [beacon_rate_hz, beacon_dropout]
  metric: est_rms_horiz_error_m    # the observers' horizontal estimation error

# Section 5.4.3 under conditions where the backstepping baseline can run at all: ideal
# 6-DOF actuator (no saturation, no lag; only surge, pitch, yaw used), no current, start
# on the path, controller at 200 Hz. Companion of ch5_compare_backstepping.yaml.
name: ch5_compare_backstepping_ideal
description: IDEAL CONDITIONS - backstepping baseline, spiral, 3-DOF actuation (surge, pitch, yaw)
vehicle: ../vehicles/mares.yaml
seed: 6
duration: 800.0
t_settle: 100.0
t_metrics_end: 740.0             # s, before the final speed ramp (LOS to a stopping point)
plant: {dt: 0.001, actuator: ideal}   # 5 plant steps per 200 Hz control tick (0.002 s did not divide it)
initial: {position: [20.0, 0.0, 2.0], euler_deg: [0, 0, 90]}   # on the path
reference:
  type: helix
  center: [0.0, 0.0]
  radius: 20.0
  z0: 2.0
  slope: 0.08
  z_max: 60.0
  v_max: 1.0
  t_ramp: 60.0
controller:
  type: backstepping
  rate: 200.0                # Hz: backstepping diverges at 50 Hz even here
  k_e: 5.0                   # eq 3.9
  K_phi: [500, 1000, 1000]   # eq 3.16 (phi is weighted by M1^2 in V2)
  K_z2: [10, 10]             # eq 3.22, pitch and yaw rate errors
  delta: [-0.2, 0.0, 0.0]    # m/s; delta_1 < 0 keeps B full rank at every forward speed
  fd_eps: 0.001              # s, alpha_dot central difference

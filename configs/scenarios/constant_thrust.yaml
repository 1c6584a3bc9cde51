# MARES under constant thrust, open loop, with a Gauss-Markov current bias and the default
# sensor suite. Shows the open-loop behaviour the controllers must fix: at speed the Munk
# moment of the added mass (Z_wdot - X_udot) overwhelms the 4.4 mm metacentric restoring
# moment, so the vehicle pitches up and loops (the quaternion plant goes through +-90 deg).
name: constant_thrust
description: MARES open loop, 15 N on each tail thruster, vertical thrusters off
vehicle: ../vehicles/mares.yaml
sensors: ../sensors/default.yaml
seed: 7
duration: 120.0                  # s
plant:
  dt: 0.005                      # s (200 Hz RK4)
  actuator: thrusters            # thrusters | ideal
current:
  gauss_markov:                  # eq 2.16: b_dot = -T^-1 b + B n
    T: [60, 60, 60, 60, 60, 60]  # s
    B: [0.5, 0.5, 0.2, 0, 0, 0]  # N/sqrt(s); stationary sigma = B sqrt(T/2)
    b_max: [5, 5, 2, 0, 0, 0]    # N, N m
  velocity_ned: [0.1, 0.05, 0.0] # m/s, constant current (relative-velocity form)
initial:
  position: [0.0, 0.0, 5.0]      # m NED (5 m deep)
  euler_deg: [0.0, 0.0, 0.0]     # deg
  nu: [0, 0, 0, 0, 0, 0]         # m/s, rad/s
command:
  thrust: [15.0, 15.0, 0.0, 0.0] # N: tail_port, tail_starboard, vertical_fore, vertical_aft

# Field suite: the sensors of the field missions. The slow_beacon.yaml suite (beacon at 1 Hz,
# 30 % dropout, 0.5 s processing delay, range-dependent noise) plus a GNSS receiver that gives
# fixes only at the surface (sensors/gnss.py), and a battery monitor (sensors/power.py; it
# needs a vehicle with a battery: section). The thesis scenarios use default.yaml or
# slow_beacon.yaml, which have neither.
ins:
  enabled: true
  rate: 50.0                 # Hz
  latency: 0.0               # s
  dropout: 0.0               # probability a sample is lost
  attitude:                  # rad
    noise_sigma: 0.002
    bias_sigma: 0.002        # stationary 1-sigma of the Gauss-Markov bias
    bias_T: 600.0            # s
  gyro:                      # rad/s
    noise_sigma: 0.001
    bias_sigma: 0.0005
    bias_T: 600.0
  velocity:                  # m/s (DVL-aided body velocity)
    noise_sigma: 0.01
    bias_sigma: 0.005
    bias_T: 600.0
depth:
  enabled: true
  rate: 10.0                 # Hz
  noise_sigma: 0.05          # m
  latency: 0.0               # s
  dropout: 0.0
beacon:
  enabled: true
  rate: 1.0                  # Hz (0.1 .. 10)
  position: [0.0, 0.0, 0.0]  # m, NED position of the transponder
  sound_speed: 1500.0        # m/s
  processing_delay: 0.5      # s, added to the acoustic travel time
  dropout: 0.3               # probability a fix is lost
  outlier_probability: 0.02  # probability a fix carries an extra gross error
  outlier_sigma: 10.0        # m, 1-sigma of that gross error (per axis)
  noise_sigma: 0.2           # m, 1-sigma per axis at zero range
  noise_per_meter: 0.002     # m of 1-sigma per metre of range
gnss:
  enabled: true
  rate: 1.0                  # Hz
  noise_sigma: 1.5           # m, 1-sigma per horizontal axis (north, east)
  latency: 0.1               # s, from the instant measured to the fix leaving the receiver
  dropout: 0.1               # probability a fix is lost at the surface (waves over the antenna)
  max_depth: 0.3             # m, fixes only while the true z of the body origin is <= this
  reacquire_s: 5.0           # s of sky view after surfacing before the first fix
power:                       # battery monitor (power module): voltage, current, charge drawn
  enabled: true
  rate: 2.0                  # Hz
  voltage_sigma: 0.02        # V, 1-sigma white noise on the terminal voltage
  current_sigma: 0.05        # A, 1-sigma white noise on the current
  latency: 0.05              # s, from the instant measured to the sample leaving the monitor

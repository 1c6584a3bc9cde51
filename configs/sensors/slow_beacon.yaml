# Slow, lossy beacon (issue 4, item 3): 30 % dropout, 0.5 s processing delay, range-dependent noise;
# scenarios set the rate (1 Hz or 0.2 Hz) with an override of beacon.rate.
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

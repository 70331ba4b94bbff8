# A BlueROV2-class vehicle's sensors and thrusters on the paper's vehicle, for
# every controller alike (the values and their sources: docs/comparison.md):
# - depth from a Bar30 (MS5837-30BA) pressure sensor read at 50 Hz: its
#   integer output steps by 0.1 mbar, about 1 mm of water
#   (depth_sensor_resolution), its RMS noise at the highest oversampling is
#   0.2 mbar, about 2 mm (depth_sensor_noise); z and z_dot from the g-h-k
#   filter, as in pressure_sensor.yaml;
# - a MEMS IMU's accelerometer: 0.01 m/s^2 of white noise per sample (a
#   noise density of order 100 ug/sqrt(Hz) over a 100 Hz bandwidth) and a
#   bias of 0.03 m/s^2 (3 mg, what remains of a few mg after calibration);
# - 20 ms from measurement to controller: one MS5837 conversion at its highest
#   oversampling takes about 18 ms, plus the driver's and the link's latency;
# - two vertical T200 thrusters: about 100 N in all (ANCHORS: +-100 N for the
#   whole vehicle), a time constant of tens of ms (50 ms), no faster than
#   1000 N/s (the full range in 0.1 s, a T200's response time), and the ESC's
#   deadband of +-25 us around 1500 us out of +-400 us: 25/400 x 100 N = 6.25 N;
# - the ESCs report no thrust: the estimators' u is the command.
/**:
  ros__parameters:
    depth_sensor_rate: 50.0
    depth_sensor_noise: 0.002
    depth_filter_theta: 0.8
    depth_sensor_resolution: 0.001
    accelerometer_noise: 0.01
    accelerometer_bias: 0.03
    measurement_delay: 0.02
    thrust_limit: 100.0
    thruster_time_constant: 0.05
    thruster_rate_limit: 1000.0
    thruster_deadband: 6.25
    estimator_thrust: commanded
    indi_delay: 0.02            # INDI pairs u with the z_ddot it caused: the sensors' 20 ms

# Use case: holding a depth under swell (waves.yaml: a 10 N heave force of 8 s
# period, near the surface), with a real vehicle's sensing and thrusters.
/**:
  ros__parameters:
    trajectory: steps
    setpoint_times: [0.0]
    setpoint_depths: [0.0]
    wave_force_amplitude: 10.0
    wave_period: 8.0
    # realistic.yaml's sensors and thrusters (sources: docs/comparison.md)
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
    indi_delay: 0.02

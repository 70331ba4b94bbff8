# Use case: depth hold, the vehicle trimmed light (positive_buoyancy.yaml's 0.2 kg
# of net lift, F_ext = -1.962 N), with a real vehicle's sensing and thrusters.
# The use a pilot flies most: the integrators and the estimators must take the
# trim; the accelerometer's bias must not move the depth held.
/**:
  ros__parameters:
    # holding one depth: the reference at rest at z_d = 0
    trajectory: steps
    setpoint_times: [0.0]
    setpoint_depths: [0.0]
    external_force: -1.962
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

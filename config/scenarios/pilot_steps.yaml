# Use case: the pilot's depth setpoints (setpoint_steps.yaml: 2 m, 4 m at 15 s,
# 3 m at 28 s, shaped by a 0.5 rad/s reference model) on a vehicle trimmed
# light (0.2 kg), with a real vehicle's sensing and thrusters. ArduSub users
# report the depth 'bouncing back' after such changes.
/**:
  ros__parameters:
    trajectory: steps
    setpoint_times: [0.0, 15.0, 28.0]
    setpoint_depths: [2.0, 4.0, 3.0]
    reference_bandwidth: 0.5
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

# Use case: a BlueROV2 Heavy flying the pilot's setpoints (1 m, 2 m at 15 s,
# 1.5 m at 28 s) trimmed light (0.2 kg), with a BlueROV2's sensing: the hull
# ArduSub's default gains are tuned for.
/**:
  ros__parameters:
    # BlueROV2 Heavy in heave (von Benzon et al. 2022, J. Mar. Sci. Eng. 10, 1898,
    # Table A1): 13.5 kg plus 18.68 kg of heave added mass, quadratic drag
    # 190 N s^2/m^2 (its linear 33 N s/m is not in Eq. 2's model), 120 N of
    # heave thrust from its four vertical T200s (Table 4); the ESC deadband
    # 25/400 of it, 7.5 N. The nominal model is the vehicle's own.
    mass: 32.18
    drag_coefficient: 190.0
    trajectory: steps
    setpoint_times: [0.0, 15.0, 28.0]
    setpoint_depths: [1.0, 2.0, 1.5]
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
    thrust_limit: 120.0
    thruster_time_constant: 0.05
    thruster_rate_limit: 1200.0
    thruster_deadband: 7.5
    estimator_thrust: commanded
    indi_delay: 0.02

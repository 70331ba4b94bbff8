# Use case: holding a depth while a 1 kg (in water) basket is picked up at 10 s
# and dropped at 25 s (payload.yaml's +9.81 N), with a real vehicle's sensing
# and thrusters.
/**:
  ros__parameters:
    trajectory: steps
    setpoint_times: [0.0]
    setpoint_depths: [0.0]
    payload_force: 9.81
    payload_pickup_time: 10.0
    payload_drop_time: 25.0
    # A BlueROV2's signal path, each seed its own draw of what is uncertain
    # (sources: docs/comparison.md, "The signal path"):
    # - depth: a Bar30 (MS5837-30BA) as ArduSub reads it: conversions at
    #   100 Hz at OSR 1024, accumulated by AP_Baro_MS56XX and averaged when
    #   ArduSub's update_altitude reads the barometer at 10 Hz (Sub.cpp);
    #   0.57 mbar RMS per conversion (0.2 mbar at OSR 8192 times sqrt(8)),
    #   about 5.7 mm of water; 0.1 mbar (1 mm) steps; 4 +- 4 ms of conversion
    #   and I2C latency beyond the common one;
    # - IMU: 0.01 m/s^2 of white noise per sample; a residual bias of
    #   0 +- 0.05 m/s^2 (either sign, up to 5 mg); 10 +- 6 ms of latency
    #   (the 20 Hz accelerometer filter INS_ACCEL_FILTER, scheduling);
    # - command: 10 +- 10 ms from the controller to the ESCs
    #   (an onboard loop: the companion computer to the autopilot);
    # - T200 thrusters: the ESC's +-25 us deadband of +-400 us, a 50 ms lag,
    #   the full range in 0.1 s, thrust about quadratic near neutral
    #   (thruster_curve 0.43: a fit of Blue Robotics' 14 V performance data
    #   within 2 % of full thrust) and 0.78 +- 0.05 as strong in reverse
    #   (3.52 / 4.52 kgf at 14 V), reverse taken upwards;
    # - the ESCs report no thrust: the estimators' u is the command.
    depth_sensor_rate: 10.0
    depth_sensor_conversions: 10
    depth_sensor_noise: 0.0057
    depth_filter_theta: 0.8
    depth_sensor_resolution: 0.001
    depth_sensor_delay: 0.004
    depth_sensor_delay_spread: 0.004
    accelerometer_noise: 0.01
    accelerometer_bias: 0.0
    accelerometer_bias_spread: 0.05
    measurement_delay: 0.01
    measurement_delay_spread: 0.006
    command_delay: 0.01
    command_delay_spread: 0.01
    thrust_limit: 100.0
    thruster_time_constant: 0.05
    thruster_rate_limit: 1000.0
    thruster_deadband: 6.25
    thruster_curve: 0.43
    thruster_reverse_ratio: 0.78
    thruster_reverse_ratio_spread: 0.05
    estimator_thrust: commanded
    indi_delay: 0.02            # INDI pairs u with the z_ddot it caused: command + IMU latency
    # The hull as its operator knows it (uncertain_vehicle.yaml): each seed
    # another vehicle, mass with added mass +-20 %, quadratic drag +-30 %; the
    # laws keep the nominal model.
    plant_mass_scale_spread: 0.2
    plant_drag_scale_spread: 0.3

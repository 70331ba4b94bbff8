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
    thrust_limit: 120.0
    thruster_time_constant: 0.05
    thruster_rate_limit: 1200.0
    thruster_deadband: 7.5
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

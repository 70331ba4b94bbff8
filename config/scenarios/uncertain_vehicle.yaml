# The realistic vehicle (realistic.yaml: Bar30, MEMS IMU, T200s, commanded
# thrust in the estimators' target) as a fleet: each seed is another vehicle
# within what a BlueROV2-class operator knows of it (core/variations.py draws
# each uniform on value +- spread from the seed's own stream):
# - mass with added mass +-20 %: heave added mass of an open-frame ROV is of
#   the order of its dry mass and known from strip theory to tens of percent;
# - quadratic drag +-30 %: the spread of identified heave drag coefficients;
# - net buoyancy +-2 N (about +-0.2 kg): trim left after ballasting, and a
#   tether's changing weight.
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
    plant_mass_scale_spread: 0.2
    plant_drag_scale_spread: 0.3
    external_force_spread: 2.0

# Default scenario of rov_depth_control: the paper's "Numerical results" section,
# with the values it leaves unstated chosen as docs/results.md explains.
# One file for every node (/**) and for `rov-depth simulate --params-file`.
/**:
  ros__parameters:
    # Plant, Eq. 2 (paper: m = 50 kg, c = 250 kg/m, noise sigma = 0.02, 500 Hz RK4)
    mass: 50.0
    drag_coefficient: 250.0
    # The world (config/scenarios/ changes these; the paper's vehicle is the model)
    plant_mass_scale: 1.0
    plant_drag_scale: 1.0
    external_force: 0.0
    payload_force: 0.0
    payload_pickup_time: 0.0
    payload_drop_time: 0.0
    wave_force_amplitude: 0.0
    wave_period: 8.0
    thruster_time_constant: 0.0
    # Realistic sensing and actuation (config/scenarios/realistic.yaml); 0: ideal, as the paper
    thruster_deadband: 0.0
    thruster_rate_limit: 0.0
    thruster_curve: 0.0
    thruster_reverse_ratio: 1.0
    command_delay: 0.0
    depth_sensor_rate: 0.0
    depth_sensor_noise: 0.0
    depth_filter_theta: 0.8
    depth_sensor_resolution: 0.0
    depth_sensor_conversions: 1
    depth_sensor_delay: 0.0
    accelerometer_noise: 0.0
    accelerometer_bias: 0.0
    measurement_delay: 0.0
    # Per-seed vehicles (core/variations.py): each seed flies these uniform on
    # [value - spread, value + spread]; 0: every seed flies the same vehicle
    plant_mass_scale_spread: 0.0
    plant_drag_scale_spread: 0.0
    external_force_spread: 0.0
    accelerometer_bias_spread: 0.0
    measurement_delay_spread: 0.0
    depth_sensor_delay_spread: 0.0
    command_delay_spread: 0.0
    thruster_reverse_ratio_spread: 0.0
    noise_std: 0.02
    plant_rate: 500.0
    initial_depth: 0.5
    initial_velocity: 0.0
    thrust_limit: 1000.0
    seed: 1
    # Reference z_d = 0.5 (1 - cos(2 pi t / 20)); or steps (config/scenarios/setpoint_steps.yaml)
    trajectory: cosine
    setpoint_times: [0.0]
    setpoint_depths: [0.0]
    reference_bandwidth: 1.0
    trajectory_amplitude: 0.5
    trajectory_period: 20.0
    # FL law, Eq. 4 (paper: lambda = 1, 200 Hz)
    lambda: 1.0
    control_rate: 200.0
    # Baseline laws (the paper's is feedback_linearization). Equal tuning
    # (core/tuning.py): every law's poles at -lambda, as Eq. 4's.
    law: feedback_linearization
    pid_bandwidth: 1.0          # = lambda: poles (s + lambda)^3
    smc_gain: 50.0
    smc_boundary: 0.1           # K/phi = 500 N s/m: the layer's pole at -K/(m phi) = -10 rad/s
    # ArduSub's cascade at equal tuning (ardusub_equal, core/ardusub.py):
    # kp = lambda/3, kv = lambda, kia = 3 lambda, kpa = 0
    psc_posz_p: 0.3333333333333333
    psc_velz_p: 1.0
    psc_accz_p: 0.0
    psc_accz_i: 3.0
    psc_accz_d: 0.0
    psc_accz_imax: 3.2          # ArduSub's IMAX 800: 0.8 throttle x 200 N / 50 kg
    # ArduSub as flown (ardusub): ArduSub's defaults (AC_PosControl.cpp, ArduSub block)
    ardusub_posz_p: 3.0
    ardusub_velz_p: 8.0
    ardusub_accz_p: 0.5
    ardusub_accz_i: 0.1
    ardusub_accz_d: 0.0
    ardusub_accz_imax: 100.0
    ardusub_velz_filt_hz: 5.0
    ardusub_accz_filt_hz: 20.0
    # The navigation filter's three poles at -1/tau: its bias estimate converges
    # within the metrics' 10 s settling window (e^-10 (1 + 10 + 50) = 0.3% left),
    # as ArduPilot's EKF converges before the dive
    ardusub_nav_time_constant: 1.0
    pilot_speed_up: 5.0         # ArduSub's PILOT_SPEED_UP default, 500 cm/s
    pilot_speed_dn: 5.0         # PILOT_SPEED_DN 0: the same as up
    pilot_accel_z: 1.0          # PILOT_ACCEL_Z, 100 cm/s^2
    # Disturbance observer: ArduPilot's filter of the acceleration loop, ACC_Z_FILT_HZ
    observer_cutoff: 20.0
    # INDI as published: u delayed by the sensors' latency, the same filter on u and z_ddot
    indi_delay: 0.0
    indi_filter_cutoff: 0.0
    # Estimators, Algs. 1-3
    estimator: perceptron
    # The u of the target u - m z_ddot: applied (measured) or commanded thrust
    estimator_thrust: applied
    learning_rate: 0.5
    train_threshold: 0.001
    train_max_iterations: 100
    rbf_centers: [-1.0, -0.5, -0.25, 0.0, 0.25, 0.5, 1.0]
    rbf_width: 0.25
    pinv_regularization: 0.001
    pinv_window: 20
    weight_limit: 10000.0
    # Experiment
    duration: 40.0

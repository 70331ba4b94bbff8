# Depth setpoints as a pilot commands them: 2 m at t = 0, 4 m at t = 15 s,
# 3 m at t = 28 s, each step shaped by a critically damped reference model of
# 0.5 rad/s (a 2 m step peaks at 0.37 m/s and 0.5 m/s^2: a descent rate an
# ROV of this size flies), instead of the paper's cosine.
/**:
  ros__parameters:
    trajectory: steps
    setpoint_times: [0.0, 15.0, 28.0]
    setpoint_depths: [2.0, 4.0, 3.0]
    reference_bandwidth: 0.5

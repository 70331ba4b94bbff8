# Realistic sensors: depth from a pressure sensor of the Bar30 class
# (MS5837-30BA: 0.2 mbar resolution, about 2 mm of water) read at 50 Hz with
# 2 mm of noise; the velocity is not measured but estimated from the readings
# by a critically damped g-h-k filter (theta = 0.8, a fading memory of a few
# readings), as on a real ROV without a DVL; z_ddot comes from the IMU.
/**:
  ros__parameters:
    depth_sensor_rate: 50.0
    depth_sensor_noise: 0.002
    depth_filter_theta: 0.8

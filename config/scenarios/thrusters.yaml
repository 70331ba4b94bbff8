# Realistic thrusters: two vertical thrusters of the Blue Robotics T200 class
# (about 4 kgf each in reverse at 16 V) limit |u| to 80 N, and a propeller
# spools up with a first-order lag of about 0.15 s; the paper's law commands
# an ideal actuator.
/**:
  ros__parameters:
    thrust_limit: 80.0
    thruster_time_constant: 0.15

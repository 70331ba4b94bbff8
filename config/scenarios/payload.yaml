# A payload picked up and dropped: the vehicle's manipulator takes a sample
# basket weighing 1.0 kg in water at t = 10 s and releases it at t = 25 s, a
# step of +9.81 N (down) in F_ext and back. Eq. 4 has no term for it; an
# estimator has to learn it twice, within the run.
/**:
  ros__parameters:
    payload_force: 9.81
    payload_pickup_time: 10.0
    payload_drop_time: 25.0
